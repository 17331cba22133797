"""Where the learners compute: ``--device auto|cpu|cuda[:N]`` of every command that trains or
acts with a network.

``auto`` (the commands' default) takes the first CUDA GPU when torch sees one and the CPU
otherwise; ``cpu`` is the CPU; ``cuda`` / ``cuda:N`` a GPU, which must exist. Networks are built
on the CPU (so a seed gives the same initial weights on every device) and then moved; what is
saved — robot checkpoints, ``resume.pt``, crowd checkpoints — is moved back to the CPU first, so
every file loads on any machine, GPU or not.
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import torch

__all__ = ["DEVICE_CHOICES", "DEVICE_HELP", "cpu_copy", "playing_device", "resolve_device"]

DEVICE_CHOICES = "auto, cpu, cuda or cuda:N"

DEVICE_HELP = ("where the networks compute: auto (a CUDA GPU when torch sees one, else the CPU;"
               " the default), cpu, cuda or cuda:N")


def resolve_device(spec: str | torch.device | None = "auto") -> torch.device:
    """The :class:`torch.device` that ``spec`` names (see the module docstring); ``ValueError``
    in one line for a name that is none of ``auto``, ``cpu``, ``cuda``, ``cuda:N``, and for a GPU
    this machine does not have."""
    import torch
    if isinstance(spec, torch.device):
        spec = str(spec)
    spec = "auto" if spec is None else str(spec).strip()
    if spec == "auto":
        return torch.device("cuda:0") if torch.cuda.is_available() else torch.device("cpu")
    if spec == "cpu":
        return torch.device("cpu")
    m = re.fullmatch(r"cuda(?::(\d+))?", spec)
    if m is None:
        raise ValueError(f"--device must be {DEVICE_CHOICES}, got {spec!r}")
    if not torch.cuda.is_available():
        raise ValueError(f"--device {spec}: torch sees no CUDA GPU on this machine (torch"
                         f" {torch.__version__}, CUDA build: {torch.version.cuda or 'none'});"
                         " use --device cpu or auto")
    index = int(m.group(1) or 0)
    count = torch.cuda.device_count()
    if index >= count:
        raise ValueError(f"--device {spec}: this machine has {count} CUDA GPU(s), cuda:0 to"
                         f" cuda:{count - 1}")
    return torch.device("cuda", index)


def cpu_copy(obj: Any) -> Any:
    """``obj`` (a state dict, an optimiser's state, nested dicts, lists and tuples of them) with
    every tensor moved to the CPU; on the CPU already, the same tensors."""
    import torch
    if isinstance(obj, torch.Tensor):
        return obj.cpu()
    if isinstance(obj, dict):
        out = type(obj)((k, cpu_copy(v)) for k, v in obj.items())
        if hasattr(obj, "_metadata"):                  # a module's state dict keeps its versions
            out._metadata = obj._metadata
        return out
    if isinstance(obj, (list, tuple)):
        return type(obj)(cpu_copy(v) for v in obj)
    return obj


def playing_device(spec: str | None, elsewhere: bool) -> torch.device:
    """The device a trained robot plays on in an evaluation: :func:`resolve_device` of ``spec``,
    except that episodes played ``elsewhere`` (worker processes, Ray tasks) act on the CPU:
    ``auto`` then means the CPU and a GPU is a one-line ``ValueError``."""
    import torch

    if elsewhere:
        if spec in (None, "auto", "cpu"):
            return torch.device("cpu")
        raise ValueError(f"--device {spec}: episodes in --workers processes or Ray tasks act on"
                         " the CPU; give --device cpu (or auto), or play in this process")
    return resolve_device(spec)
