"""Crowd models: the human-policy protocol, a registry, and the built-in models.

``make(name_or_spec, **params)`` builds a model from a registered name (``"orca"``,
``"linear"``, ``"social_force"``, ``"learned"``), a ``"package.module:Class"`` string, a class, or returns an
already-built object.
``register(name, target)`` adds a name. Models are imported lazily, so the registry costs nothing
until a model is built (``learned`` reads its checkpoint with torch; the others need no torch).
"""

from __future__ import annotations

import importlib
from typing import Any

from .base import (CrowdSpec, HumanPolicy, HumanPolicyProtocol, human_obs_dim,
                   split_human_obs)

_REGISTRY: dict[str, str | type] = {
    "orca": "crowdnav_mz.policies.orca:ORCA",
    "linear": "crowdnav_mz.policies.linear:Linear",
    "social_force": "crowdnav_mz.policies.social_force:SocialForce",
    "learned": "crowdnav_mz.policies.learned:Learned",
}


def register(name: str, target: str | type) -> None:
    """Register a crowd model under ``name`` (a class or a ``"module:Class"`` string)."""
    if not isinstance(name, str) or not name or ":" in name:
        raise ValueError(f"a policy name must be a non-empty string without ':', got {name!r}")
    _REGISTRY[name] = target


def available() -> list[str]:
    """Registered crowd-model names."""
    return sorted(_REGISTRY)


def resolve(spec: str | type) -> type:
    """The class a name or ``"module:Class"`` string refers to."""
    if isinstance(spec, type):
        return spec
    if not isinstance(spec, str):
        raise TypeError(f"a crowd policy is a name, 'module:Class', class or object; got {spec!r}")
    target = _REGISTRY.get(spec, spec)
    if isinstance(target, type):
        return target
    if ":" not in target:
        raise ValueError(f"unknown crowd policy {spec!r}; registered: {', '.join(available())};"
                         " or give 'package.module:Class'")
    module_name, _, attr = target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ValueError(f"crowd policy {spec!r}: cannot import module {module_name!r}: {exc}") from exc
    try:
        cls = getattr(module, attr)
    except AttributeError as exc:
        raise ValueError(f"crowd policy {spec!r}: module {module_name!r} has no {attr!r}") from exc
    return cls


def make(spec: Any, **params: Any):
    """Build a crowd model (see the module docstring); the result has ``reset`` and ``act``."""
    if not isinstance(spec, (str, type)):
        if params:
            raise ValueError("parameters given for an already-built crowd policy object")
        policy = spec
    else:
        policy = resolve(spec)(**params)
    if not isinstance(policy, HumanPolicyProtocol):
        raise TypeError(f"crowd policy {policy!r} must have reset(seed) and act(obs) methods")
    return policy


__all__ = ["CrowdSpec", "HumanPolicy", "HumanPolicyProtocol", "available", "human_obs_dim",
           "make", "register", "resolve", "split_human_obs"]
