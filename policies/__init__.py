"""Crowd models: the human-policy protocol, a registry, and the built-in models.

``make(name_or_spec, **params)`` builds a model from a registered name (``"orca"``,
``"linear"``, ``"social_force"``, ``"social_force_body"``, ``"learned"``, ``"learned_reactive"``,
and, with the optional JuPedSim extra installed, ``"jupedsim_cfsm"``,
``"jupedsim_cfsm_weidmann"``, ``"jupedsim_sfm"`` and ``"jupedsim_avm"``), a
``"package.module:Class"`` string, a class, or returns an already-built object. A ``"package.module:Class"`` string must name a class with ``reset(seed)``
and ``act(obs)``; anything else is a ``ValueError`` saying what is missing, before it is built.
``register(name, target)`` adds a name. Models are imported lazily, so the registry costs nothing
until a model is built (``learned`` reads its checkpoint with torch; the others need no torch).
"""

from __future__ import annotations

import importlib
import inspect
from typing import Any

from crowdnav_mz.spaces import CrowdSpec, HumanPolicyProtocol, human_obs_dim, split_human_obs

from .base import HumanPolicy

CROWD_METHODS = ("reset(seed)", "act(obs)")
"""What a crowd model must have (:class:`~crowdnav_mz.spaces.HumanPolicyProtocol`)."""

_REGISTRY: dict[str, str | type] = {
    "orca": "crowdnav_mz.policies.orca:ORCA",
    "linear": "crowdnav_mz.policies.linear:Linear",
    "social_force": "crowdnav_mz.policies.social_force:SocialForce",
    "social_force_body": "crowdnav_mz.policies.body_force:BodySocialForce",
    "jupedsim_cfsm": "crowdnav_mz.policies.jupedsim_crowd:JuPedSimSpeedModel",
    "jupedsim_cfsm_weidmann": "crowdnav_mz.policies.jupedsim_crowd:JuPedSimSpeedModelWeidmann",
    "jupedsim_sfm": "crowdnav_mz.policies.jupedsim_crowd:JuPedSimSocialForce",
    "jupedsim_avm": "crowdnav_mz.policies.jupedsim_crowd:JuPedSimAnticipationModel",
    "learned": "crowdnav_mz.policies.learned:Learned",
    "learned_reactive": "crowdnav_mz.policies.learned:LearnedReactive",
}


def register(name: str, target: str | type) -> None:
    """Register a crowd model under ``name`` (a class or a ``"module:Class"`` string)."""
    if not isinstance(name, str) or not name or ":" in name:
        raise ValueError(f"a policy name must be a non-empty string without ':', got {name!r}")
    _REGISTRY[name] = target


def available() -> list[str]:
    """Registered crowd-model names."""
    return sorted(_REGISTRY)


def load_object(target: str, what: str = "plug-in") -> Any:
    """The object a ``"package.module:Name"`` string names; ``ValueError`` naming ``what`` and
    the string when the module cannot be imported or has no such name."""
    module_name, _, attr = target.partition(":")
    if not module_name or not attr:
        raise ValueError(f"{what} {target!r}: give 'package.module:Class'")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ValueError(f"{what} {target!r}: cannot import module {module_name!r}: {exc}") from exc
    try:
        return getattr(module, attr)
    except AttributeError as exc:
        raise ValueError(f"{what} {target!r}: module {module_name!r} has no {attr!r}") from exc


def missing_methods(cls: type, methods: tuple[str, ...] = CROWD_METHODS) -> list[str]:
    """The methods of ``methods`` (``"name(args)"``) that ``cls`` lacks or has as non-callables."""
    return [m for m in methods if not callable(getattr(cls, m.partition("(")[0], None))]


def resolve(spec: str | type) -> type:
    """The class a name or ``"module:Class"`` string refers to, checked to be a crowd model:
    a class with ``reset(seed)`` and ``act(obs)`` (:class:`HumanPolicyProtocol`); otherwise
    ``ValueError`` saying what is missing."""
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
    cls = load_object(target, "crowd policy")
    if not isinstance(cls, type):
        raise ValueError(f"crowd policy {spec!r} is a {type(cls).__name__}, not a class; give"
                         " 'package.module:Class' naming a crowd model")
    missing = missing_methods(cls)
    if missing:
        raise ValueError(f"crowd policy {spec!r}: {cls.__module__}.{cls.__qualname__} is not a crowd"
                         f" model: it has no {' and no '.join(missing)} method (a crowd model has"
                         f" {' and '.join(CROWD_METHODS)}; see crowdnav_mz.policies.base)")
    return cls


def make(spec: Any, **params: Any):
    """Build a crowd model (see the module docstring); the result has ``reset`` and ``act``.
    Parameters the class does not take are a ``ValueError`` naming them."""
    if not isinstance(spec, (str, type)):
        if params:
            raise ValueError("parameters given for an already-built crowd policy object")
        policy = spec
    else:
        cls = resolve(spec)
        try:
            inspect.signature(cls).bind(**params)
        except TypeError as exc:
            raise ValueError(f"crowd policy {spec if isinstance(spec, str) else cls.__name__!r}:"
                             f" {exc}") from None
        except ValueError:                      # no signature to check (a builtin): let it try
            pass
        policy = cls(**params)
    if not isinstance(policy, HumanPolicyProtocol):
        raise TypeError(f"crowd policy {policy!r} must have reset(seed) and act(obs) methods")
    return policy


__all__ = ["CrowdSpec", "HumanPolicy", "HumanPolicyProtocol", "available", "human_obs_dim",
           "load_object", "make", "missing_methods", "register", "resolve", "split_human_obs"]
