"""Trained robots that ship with the suite, by name: the files in ``crowdnav_mz/agents/pretrained/``
(what they hold: :mod:`crowdnav_mz.pretrained`). :func:`crowdnav_mz.agents.checkpoint.load_robot`
(``pretrained=NAME``) loads one.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from crowdnav_mz.datafiles import FORMAT, load_data


def data_dir() -> Path:
    """The folder of the shipped robots."""
    return Path(__file__).resolve().parent / "pretrained"


def check_name(name: Any) -> None:
    """``ValueError`` unless ``name`` can name a shipped robot: a plain file name, no path."""
    if not isinstance(name, str) or not name or "/" in name or name.startswith("."):
        raise ValueError(f"pretrained robot name must be a plain name, got {name!r}")


def available() -> list[str]:
    """Names of the shipped robots."""
    d = data_dir()
    return sorted(p.stem for p in d.glob("*.pt")) if d.is_dir() else []


def path(name: str) -> Path:
    """The file of shipped robot ``name``; ``ValueError`` listing the names if there is none."""
    check_name(name)
    p = data_dir() / f"{name}.pt"
    if not p.is_file():
        names = ", ".join(available()) or "none"
        raise ValueError(f"no pretrained robot {name!r}; shipped: {names}")
    return p


def manifest(name: str) -> dict[str, Any]:
    """The manifest stored in shipped robot ``name``."""
    p = path(name)
    d = load_data(p, FORMAT)
    try:
        return dict(d["metrics"]["manifest"])
    except (KeyError, TypeError):
        raise ValueError(f"{str(p)!r}: a robot checkpoint without a manifest, not a shipped"
                         " robot") from None
