"""Checkpoints: small, self-describing files that rebuild a trained robot.

A checkpoint (``torch.save`` of a plain dict, written atomically: temporary file, then
``os.replace``) holds ``format`` (``"crowdnav-mz/checkpoint"``), ``version``, ``label``,
``model`` (:class:`~crowdnav_mz.agents.networks.ModelConfig` as a dict), ``train`` (the
:class:`~crowdnav_mz.agents.d3qn.TrainConfig`), ``scenario`` (the training scenario as a dict),
``time_step_s``, ``v_pref``, ``reward_weights``, ``episode`` (episodes trained), ``metrics``
(e.g. the validation summary) and ``networks`` (Q network, state predictor, curiosity weights).
The training-state file of ``--resume`` is a separate, larger file (replay buffer, optimisers,
random generators): see :mod:`crowdnav_mz.train`.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch

from crowdnav_mz.agents.d3qn import D3QNLearner, TrainConfig
from crowdnav_mz.agents.networks import ModelConfig
from crowdnav_mz.scenario import RewardSpec

FORMAT = "crowdnav-mz/checkpoint"
VERSION = 1


@dataclass
class Checkpoint:
    learner: D3QNLearner
    label: str
    scenario: dict[str, Any]
    episode: int
    metrics: dict[str, Any]


def save_torch_atomic(obj: Any, path: str | os.PathLike) -> None:
    """``torch.save`` to a temporary file in the same directory, then rename over ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    os.close(fd)
    try:
        torch.save(obj, tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)          # mkstemp makes it private; a checkpoint is not
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def checkpoint_dict(learner: D3QNLearner, *, label: str, scenario: dict[str, Any], episode: int,
                    metrics: dict[str, Any] | None = None) -> dict[str, Any]:
    return {"format": FORMAT, "version": VERSION, "label": label,
            "model": learner.model_config.to_dict(), "train": asdict(learner.train_config),
            "scenario": scenario, "time_step_s": learner.time_step_s, "v_pref": learner.v_pref,
            "reward_weights": asdict(learner.reward_weights), "episode": int(episode),
            "metrics": dict(metrics or {}), "parameters": learner.parameter_counts(),
            "networks": learner.networks_state()}


def save_checkpoint(path: str | os.PathLike, learner: D3QNLearner, **info: Any) -> None:
    save_torch_atomic(checkpoint_dict(learner, **info), path)


def learner_from_dict(d: dict[str, Any]) -> D3QNLearner:
    learner = D3QNLearner(ModelConfig(**d["model"]), TrainConfig(**d["train"]),
                          time_step_s=d["time_step_s"], v_pref=d["v_pref"],
                          reward_weights=RewardSpec(**d["reward_weights"]))
    learner.load_networks(d["networks"])
    learner.update_target()
    return learner


def load_checkpoint(path: str | os.PathLike, map_location: str = "cpu") -> Checkpoint:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {str(path)!r} does not exist")
    try:
        d = torch.load(path, map_location=map_location, weights_only=False)
    except Exception as exc:  # noqa: BLE001 - any unpickling failure means "not ours"
        raise ValueError(f"{path}: not a readable checkpoint ({exc})") from exc
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise ValueError(f"{path}: not a crowdnav-mz checkpoint (no format {FORMAT!r})")
    if d.get("version") != VERSION:
        raise ValueError(f"{path}: checkpoint version {d.get('version')!r}, this code reads {VERSION}")
    return Checkpoint(learner_from_dict(d), d["label"], d["scenario"], d["episode"], d["metrics"])
