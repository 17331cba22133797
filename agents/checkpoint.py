"""Robot checkpoints: small, self-describing files that rebuild a trained robot, and
:func:`load_robot`, the one way every command loads a trained robot.

A checkpoint (``torch.save`` of a plain dict, written atomically: temporary file, then
``os.replace``) holds ``format`` (``"crowdnav-mz/checkpoint"``), ``version``, ``label``,
``model`` (:class:`~crowdnav_mz.agents.networks.ModelConfig` as a dict), ``train`` (the
:class:`~crowdnav_mz.agents.d3qn.TrainConfig`), ``scenario`` (the training scenario as a dict;
for a run on several, ``{"name": "a+b", "crowd": {"policy": …}, "mix": [each one's dict]}``),
``time_step_s``, ``v_pref``, ``reward_weights``, ``episode`` (episodes trained), ``metrics``
(e.g. the validation summary) and ``networks`` (Q network, state predictor, curiosity weights).
The training-state file of ``--resume`` is a separate, larger file (replay buffer, optimisers,
random generators): see :mod:`crowdnav_mz.train`.

Every file is read as data only, through :func:`crowdnav_mz.datafiles.load_data` (the formats,
:func:`~crowdnav_mz.datafiles.load_data` and :func:`~crowdnav_mz.datafiles.save_torch_atomic`
are importable from here too).
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any, Mapping

from crowdnav_mz.agents import shipped
from crowdnav_mz.datafiles import (CROWD_FORMAT, CROWD_RESUME_FORMAT, CROWD_VERSION, FORMAT, KINDS,
                                   RESUME_FORMAT, RESUME_VERSION, VERSION, kind_of, load_data,
                                   save_torch_atomic)
from crowdnav_mz.files import FileWriteError, first_line

if TYPE_CHECKING:
    from crowdnav_mz.agents.d3qn import D3QNLearner, D3QNRobot

__all__ = ["CROWD_FORMAT", "CROWD_RESUME_FORMAT", "CROWD_VERSION", "FORMAT", "KINDS", "RESUME_FORMAT",
           "RESUME_VERSION", "VERSION", "Checkpoint", "CheckpointWriteError", "as_arrays", "as_tensors",
           "checkpoint_dict", "kind_of", "learner_from_dict", "load_checkpoint", "load_data",
           "load_robot", "load_robot_ref", "save_checkpoint", "save_torch_atomic"]

CheckpointWriteError = FileWriteError
"""A file could not be written (the disk is full, the directory is read-only, …): an ``OSError``
naming the file (:class:`crowdnav_mz.files.FileWriteError`)."""


@dataclass
class Checkpoint:
    """A robot checkpoint read back (:func:`load_checkpoint`), its learner rebuilt."""

    learner: D3QNLearner
    label: str
    scenario: dict[str, Any]
    episode: int
    metrics: dict[str, Any]


def checkpoint_dict(learner: D3QNLearner, *, label: str, scenario: dict[str, Any], episode: int,
                    metrics: dict[str, Any] | None = None) -> dict[str, Any]:
    """The robot checkpoint of ``learner`` as a dict (the layout of the module docstring)."""
    return {"format": FORMAT, "version": VERSION, "label": label,
            "model": learner.model_config.to_dict(), "train": asdict(learner.train_config),
            "scenario": scenario, "time_step_s": learner.time_step_s, "v_pref": learner.v_pref,
            "reward_weights": asdict(learner.reward_weights), "episode": int(episode),
            "metrics": dict(metrics or {}), "parameters": learner.parameter_counts(),
            "networks": learner.networks_state()}


def save_checkpoint(path: str | os.PathLike, learner: D3QNLearner, **info: Any) -> None:
    """Write :func:`checkpoint_dict` of ``learner`` (``info``: its keywords) atomically."""
    save_torch_atomic(checkpoint_dict(learner, **info), path)


def as_tensors(state: Mapping[str, Any]) -> dict[str, Any]:
    """``state`` with its numpy arrays as torch tensors (sharing memory), so that a file holding
    it needs no allow-listed type to load; :func:`as_arrays` undoes it."""
    import numpy as np
    import torch

    return {k: torch.from_numpy(v) if isinstance(v, np.ndarray) else v for k, v in state.items()}


def as_arrays(state: Mapping[str, Any]) -> dict[str, Any]:
    """``state`` with its torch tensors as numpy arrays (numpy arrays stay as they are)."""
    import torch

    return {k: v.numpy() if isinstance(v, torch.Tensor) else v for k, v in state.items()}


def learner_from_dict(d: dict[str, Any], device: Any = "cpu") -> D3QNLearner:
    """The learner a robot checkpoint's dict describes, its networks loaded, on ``device``."""
    from crowdnav_mz.agents.d3qn import D3QNLearner, TrainConfig
    from crowdnav_mz.agents.networks import ModelConfig
    from crowdnav_mz.scenario import RewardSpec

    learner = D3QNLearner(ModelConfig(**d["model"]), TrainConfig(**d["train"]),
                          time_step_s=d["time_step_s"], v_pref=d["v_pref"],
                          reward_weights=RewardSpec(**d["reward_weights"]), device=device)
    learner.load_networks(d["networks"])
    learner.update_target()
    return learner


def load_checkpoint(path: str | os.PathLike, map_location: str = "cpu",
                    device: Any = "cpu") -> Checkpoint:
    """A robot checkpoint (:data:`FORMAT`), its learner rebuilt on ``device`` (the file is read
    onto ``map_location`` first: the CPU, so a file from any machine loads)."""
    d = load_data(path, FORMAT, map_location)
    try:
        return Checkpoint(learner_from_dict(d, device), d["label"], d["scenario"], d["episode"],
                          d["metrics"])
    except (KeyError, TypeError, RuntimeError) as exc:
        raise ValueError(f"{str(path)!r}: a robot checkpoint with missing or mismatched parts"
                         f" ({type(exc).__name__}: {first_line(exc)})") from None


def load_robot(checkpoint: str | os.PathLike | None = None, pretrained: str | None = None, *,
               compile: bool = False, threads: int | None = None,
               map_location: str = "cpu", device: Any = "cpu",
               plan_discomfort: float | None = None,
               plan_discomfort_dist_m: float | None = None,
               plan_foresight: tuple[float, float] | None = None,
               route: Any = None) -> Any:
    """A trained robot (:class:`~crowdnav_mz.agents.d3qn.D3QNRobot`) from a robot checkpoint
    (``best.pt`` / ``last.pt`` of a run; the robot is named by the checkpoint's label) or the
    shipped robot named ``pretrained`` (:mod:`crowdnav_mz.agents.shipped`; named so): exactly one
    of the two. ``threads`` sets torch's CPU threads first; ``compile`` runs the planner through
    ``torch.compile`` (:meth:`~crowdnav_mz.agents.d3qn.D3QNLearner.compile`); ``device`` is where
    the robot's networks act (:func:`crowdnav_mz.agents.device.resolve_device`: ``auto``, ``cpu``,
    ``cuda``, ``cuda:N``). ``plan_discomfort`` / ``plan_discomfort_dist_m``: the planner's
    discomfort weight and distance, where they should differ from the trained ones
    (:meth:`~crowdnav_mz.agents.d3qn.D3QNLearner.set_planning_discomfort`); ``plan_foresight``
    ``(horizon_s, weight)``: the planner's foresight
    (:meth:`~crowdnav_mz.agents.d3qn.D3QNLearner.set_planning_foresight`); ``route`` (a
    :class:`~crowdnav_mz.agents.route.RouteConfig`): the robot comes wrapped in
    :class:`~crowdnav_mz.agents.route.RouteRecovery`, which routes it round what blocks it when
    it stalls.

    ``ValueError`` for neither or both, for an unknown shipped name and for a file that is not a
    robot checkpoint (:func:`load_checkpoint`); ``FileNotFoundError`` for a missing file."""
    if (checkpoint is None) == (pretrained is None):
        raise ValueError("load_robot needs a robot checkpoint or the name of a shipped robot, one"
                         " of the two")
    import torch

    from crowdnav_mz.agents.d3qn import D3QNRobot

    if threads is not None:
        torch.set_num_threads(threads)
    path = checkpoint if pretrained is None else shipped.path(pretrained)
    ckpt = load_checkpoint(path, map_location, device)
    robot = D3QNRobot(ckpt.learner, name=ckpt.label if pretrained is None else pretrained)
    robot.learner.set_planning_discomfort(plan_discomfort, plan_discomfort_dist_m)
    if plan_foresight is not None:
        robot.learner.set_planning_foresight(*plan_foresight)
    if compile:
        robot.learner.compile()
    if route is not None:
        from crowdnav_mz.agents.route import RouteRecovery

        return RouteRecovery(robot, route)
    return robot


def load_robot_ref(ref: str | os.PathLike, **kwargs: Any) -> D3QNRobot:
    """A trained robot from a reference a user types: a run directory (its ``best.pt``; the robot
    is named after the directory), a checkpoint file (named after it, or ``RUN/best`` for a run's
    ``best.pt`` / ``last.pt``) or a shipped robot's name. ``kwargs`` go to :func:`load_robot`;
    ``ValueError`` names a reference that is none of the three."""
    from pathlib import Path

    p = Path(ref)
    if p.is_dir():
        if not (p / "best.pt").is_file():
            raise ValueError(f"{str(ref)!r}: a run directory without best.pt")
        robot = load_robot(p / "best.pt", **kwargs)
        robot.name = p.name
        return robot
    if p.is_file():
        robot = load_robot(p, **kwargs)
        robot.name = p.stem if p.stem not in ("best", "last") else f"{p.parent.name}/{p.stem}"
        return robot
    if str(ref) in shipped.available():
        return load_robot(pretrained=str(ref), **kwargs)
    raise ValueError(f"{str(ref)!r} is neither a run directory, a checkpoint file nor a shipped robot"
                     f" ({', '.join(shipped.available()) or 'none shipped'})")
