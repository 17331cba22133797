"""Files the suite saves with torch: written atomically, and read as data only.

Every such file — robot checkpoints (:mod:`crowdnav_mz.agents.checkpoint`), learned-crowd
checkpoints (:mod:`crowdnav_mz.policies.learned`) and the ``resume.pt`` of both trainers — is
written by :func:`save_torch_atomic` and read by :func:`load_data`:
``torch.load(weights_only=True)``, which builds tensors, numbers, strings and containers and
nothing else, so a file can never run code while it is read. The only other types it builds are
numpy arrays and their dtypes, which resume files written before they stored tensors hold. Each
file names its kind in ``format`` (:data:`KINDS`); a file of another kind, or no file of ours at
all (a crafted pickle, a truncated or empty file, random bytes), is refused with a
``ValueError`` that names the path, what it is not, and what it is where that can be told.

Imports torch only when it reads or writes a file.
"""

from __future__ import annotations

import os
import re
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from crowdnav_mz.files import first_line, write_atomically

FORMAT = "crowdnav-mz/checkpoint"
VERSION = 1
CROWD_FORMAT = "crowdnav-mz/learned-humans"
"""Learned-crowd checkpoints (``best.pt`` / ``last.pt`` of ``train_humans``)."""
CROWD_VERSION = 2
RESUME_FORMAT = "crowdnav-mz/resume"
"""The training state (``resume.pt``) of ``python -m crowdnav_mz.train``."""
CROWD_RESUME_FORMAT = "crowdnav-mz/crowd-resume"
"""The training state (``resume.pt``) of ``python -m crowdnav_mz.train_humans``."""
COTRAIN_RESUME_FORMAT = "crowdnav-mz/cotrain-resume"
"""The training state (``resume.pt``) of ``python -m crowdnav_mz.cotrain``."""
RESUME_VERSION = 1


@dataclass(frozen=True)
class Kind:
    """A kind of file: what to call it, the version this code reads, where it belongs."""

    noun: str
    version: int
    use: str

    @property
    def name(self) -> str:
        return f"a {self.noun}"


KINDS: dict[str, Kind] = {
    FORMAT: Kind("robot checkpoint", VERSION,
                 "robot checkpoints load with --checkpoint"),
    CROWD_FORMAT: Kind("learned-crowd checkpoint", CROWD_VERSION,
                       "crowd checkpoints load with --humans learned --humans-checkpoint"),
    RESUME_FORMAT: Kind("robot training run's resume.pt", RESUME_VERSION,
                        "resume.pt is read by train --resume; its robot is the run's best.pt or last.pt"),
    CROWD_RESUME_FORMAT: Kind("crowd training run's resume.pt", RESUME_VERSION,
                              "resume.pt is read by train_humans --resume; its crowd is the run's"
                              " best.pt or last.pt"),
    COTRAIN_RESUME_FORMAT: Kind("co-training run's resume.pt", RESUME_VERSION,
                                "resume.pt is read by cotrain --resume; its robot is the run's"
                                " robot.pt, its crowd crowd.pt"),
}

# Resume files from before they named their format: recognised by their keys.
_LEGACY_KEYS = {RESUME_FORMAT: {"run_config", "episode", "learner", "buffer", "rng"},
                CROWD_RESUME_FORMAT: {"run_config", "update", "net", "optimizer"}}


def _numpy_globals() -> list[Any]:
    """The only types besides torch's own that :func:`load_data` builds: numpy arrays (rebuilt
    by numpy's ``_reconstruct``) of float32, float64, int64 or bool, as old resume files hold
    them. None of them runs code."""
    import numpy as np

    core = getattr(np, "_core", None) or np.core        # numpy 2 renamed numpy.core
    reconstruct = core.multiarray._reconstruct
    return [reconstruct, (reconstruct, "numpy.core.multiarray._reconstruct"),  # numpy 1 pickles
            np.ndarray, np.dtype, type(np.dtype(np.float32)), type(np.dtype(np.int64)),
            type(np.dtype(np.float64)), type(np.dtype(np.bool_))]


def save_torch_atomic(obj: Any, path: str | os.PathLike) -> None:
    """``torch.save`` through :func:`crowdnav_mz.files.write_atomically`: a temporary file in the
    same directory, renamed over ``path``. If the write fails — a full disk, a read-only
    directory — ``path`` is left as it was and :class:`~crowdnav_mz.files.FileWriteError` (an
    ``OSError``) names it."""
    import torch

    write_atomically(path, lambda file: torch.save(obj, file))


def kind_of(data: Any) -> str | None:
    """The format of a loaded file (one of :data:`KINDS`), or None if it is none of ours."""
    if not isinstance(data, Mapping):
        return None
    fmt = data.get("format")
    if fmt in KINDS:
        return fmt
    if fmt is None:
        for legacy, keys in _LEGACY_KEYS.items():
            if keys <= set(data):
                return legacy
    return None


def load_data(path: str | os.PathLike, fmt: str, map_location: str = "cpu") -> dict[str, Any]:
    """Read the file at ``path`` as data only (see the module docstring) and check that it is of
    kind ``fmt`` (a key of :data:`KINDS`) in the version this code reads.

    ``FileNotFoundError`` if there is no such file; ``ValueError`` naming the path and what it is
    not for anything else; ``OSError`` if it cannot be read."""
    import torch

    kind = KINDS[fmt]
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{kind.noun} {str(path)!r} does not exist")
    if not path.is_file():
        raise ValueError(f"{str(path)!r} is not {kind.name}: it is a directory, not a file")
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", "Detected pickle protocol", UserWarning)
            with torch.serialization.safe_globals(_numpy_globals()):
                data = torch.load(path, map_location=map_location, weights_only=True)
    except OSError:
        raise
    except Exception as exc:  # noqa: BLE001 - whatever a weights-only load refuses is not ours
        raise ValueError(f"{str(path)!r} is not {kind.name}: {_why_unreadable(exc)}") from None
    found = kind_of(data)
    if found != fmt:
        if found is None:
            raise ValueError(f"{str(path)!r} is not {kind.name}: it is no file of this suite"
                             f" (no format {fmt!r})")
        raise ValueError(f"{str(path)!r} is {KINDS[found].name}, not {kind.name}"
                         f" ({KINDS[found].use})")
    version = data.get("version", RESUME_VERSION if fmt in _LEGACY_KEYS else None)
    if version != kind.version:
        raise ValueError(f"{str(path)!r}: {kind.noun} version"
                         f" {version!r}, this code reads version {kind.version}")
    return data


def _why_unreadable(exc: Exception) -> str:
    """One line on why ``torch.load(weights_only=True)`` refused a file."""
    text = str(exc)
    code = re.search(r"GLOBAL ([\w.]+)|got <class '([\w.]+)'>", text)
    if code:
        name = next(g for g in code.groups() if g)
        return (f"it holds Python objects ({name}) that would have to run code to load, and files"
                " are loaded as data only")
    if isinstance(exc, EOFError):
        return "it is empty or truncated"
    if "zip archive" in text or "central directory" in text:
        return "it is truncated or corrupt (its zip archive is incomplete)"
    detail = re.search(r"WeightsUnpickler error: \s*(.+)", text)
    reason = detail.group(1).strip() if detail else first_line(exc)
    return f"it is not a torch file, or it is corrupt ({reason})"
