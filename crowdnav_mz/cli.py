"""What every command shares: one-line errors, and options declared once.

Errors a user causes
--------------------
Commands catch :data:`USER_ERRORS` and report them with :func:`fail`: ``prog: error: …`` on one
line, exit status 2; :class:`CommandParser` does the same for argparse's own errors.

Options declared once
---------------------
A trainer's options are the fields of a dataclass; each field that is a command-line option is
made with :func:`option`, which holds its help text, its flag (``--name-with-dashes`` unless
given) and anything else argparse needs. :func:`add_options` adds them to a parser (in field
order), :func:`options_from_args` builds the dataclass from the parsed arguments, and
:func:`command_line` writes the shortest command line that gives a dataclass's values. A field
made without :func:`option` is not on the command line.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shlex
from typing import Any, NoReturn

USER_ERRORS = (ValueError, KeyError, OSError)
"""What a command reports as one line and a non-zero exit instead of a traceback: a bad option,
name or value (``ValueError``, ``ScenarioError`` among them, and ``KeyError`` for an unknown
key), and a file that is missing, not ours or cannot be written (``OSError``: missing paths,
an ``--out`` that is a file, a full disk). Every other exception is a bug and keeps its
traceback."""


class CommandParser(argparse.ArgumentParser):
    """The commands' argument parser: an error is one line, ``prog: error: …``, and exit status
    2 — argparse's words without its usage block (``--help`` prints that)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {' '.join(str(message).split())}\n")


def fail(parser: argparse.ArgumentParser, exc: BaseException) -> NoReturn:
    """Report ``exc`` (one of :data:`USER_ERRORS`) as ``prog: error: …`` on one line and exit
    with status 2."""
    message = exc.args[0] if isinstance(exc, KeyError) and exc.args else str(exc)
    parser.exit(2, f"{parser.prog}: error: {' '.join(str(message).split())}\n")


# --- options declared once ---------------------------------------------------------------------

_UNSET = object()


def option(default: Any, help: str, *, flag: str | None = None, cli_default: Any = _UNSET,
           off: tuple[str, str] | None = None, **argparse_kwargs: Any) -> Any:
    """A dataclass field that is also a command-line option.

    ``flag`` is its flag (default ``--`` and the field's name with dashes); ``cli_default`` the
    value the parser gives when the flag is absent, where it differs from ``default`` (the
    command then fills it in); ``off = (flag, help)`` adds a second flag, exclusive with the
    first, that sets the value to None. Other keywords go to ``add_argument`` (``type``,
    ``choices``, ``metavar``, ``nargs``, ``action``). Without ``type`` and ``action`` the type
    is the default's; a boolean is a switch: ``--no-…`` as ``flag`` turns it off, a False
    default is turned on by its flag, a True one gets ``--flag`` / ``--no-flag``. A list or dict
    default is copied for each instance."""
    metadata = {"help": help, "flag": flag, "off": off, "argparse": argparse_kwargs,
                "cli_default": cli_default}
    if isinstance(default, (list, dict)):
        return dataclasses.field(default_factory=lambda: type(default)(default),
                                 metadata={"option": metadata})
    return dataclasses.field(default=default, metadata={"option": metadata})


def _options(cls: type) -> list[tuple[dataclasses.Field, dict[str, Any]]]:
    return [(f, f.metadata["option"]) for f in dataclasses.fields(cls) if "option" in f.metadata]


def _default(f: dataclasses.Field) -> Any:
    return f.default_factory() if f.default is dataclasses.MISSING else f.default


def _flag(f: dataclasses.Field, meta: dict[str, Any]) -> str:
    return meta["flag"] or "--" + f.name.replace("_", "-")


def _cli_default(f: dataclasses.Field, meta: dict[str, Any]) -> Any:
    return _default(f) if meta["cli_default"] is _UNSET else meta["cli_default"]


def _switch(f: dataclasses.Field, meta: dict[str, Any], flag: str, default: Any) -> Any:
    """The argparse action of a boolean option (see :func:`option`), or None for another."""
    if not isinstance(default, bool) or "action" in meta["argparse"]:
        return None
    if flag == "--no-" + f.name.replace("_", "-"):
        return "store_false"
    return argparse.BooleanOptionalAction if default else "store_true"


def add_options(parser: argparse.ArgumentParser, cls: type) -> None:
    """Add the options of dataclass ``cls`` (see :func:`option`) to ``parser``, in field order;
    each stores its value under the field's name."""
    for f, meta in _options(cls):
        flag, kwargs, default = _flag(f, meta), dict(meta["argparse"]), _cli_default(f, meta)
        switch = _switch(f, meta, flag, default)
        if switch is not None:
            kwargs["action"] = switch
        elif "action" not in kwargs and "type" not in kwargs and default is not None:
            kwargs["type"] = type(default)
        if "action" not in kwargs and "metavar" not in kwargs and flag[2:] != f.name.replace("_", "-"):
            kwargs["metavar"] = flag[2:].replace("-", "_").upper()
        group = parser.add_mutually_exclusive_group() if meta["off"] else parser
        group.add_argument(flag, dest=f.name, default=default, help=meta["help"], **kwargs)
        if meta["off"]:
            off_flag, off_help = meta["off"]
            group.add_argument(off_flag, dest=f.name, action="store_const", const=None, help=off_help)


def option_tokens(cls: type, name: str, value: str) -> list[str]:
    """The command-line tokens that give option ``name`` of dataclass ``cls`` the value written
    ``value``: ``[flag, *value.split()]``, or for a switch (``true`` / ``false``) its flag, its
    ``--no-`` flag, or nothing where the value is the one the parser gives without it.
    ``ValueError`` for an unknown option or a switch's value that is neither."""
    found = [(f, meta) for f, meta in _options(cls) if f.name == name]
    if not found:
        raise ValueError(f"{name!r} is not an option")
    f, meta = found[0]
    flag, default = _flag(f, meta), _cli_default(f, meta)
    switch = _switch(f, meta, flag, default)
    if switch is None:
        return [flag, *value.split()]
    if value.lower() not in ("true", "false"):
        raise ValueError(f"{name} is a switch; its values are true and false")
    on = value.lower() == "true"
    if switch is argparse.BooleanOptionalAction:
        return [flag if on else "--no-" + flag[2:]]
    # a one-way switch: its flag gives the value opposite to the parser's default
    return [flag] if on != default else []


def options_from_args(cls: type, args: argparse.Namespace, **values: Any) -> Any:
    """An instance of dataclass ``cls`` from parsed arguments (``values`` add to or replace
    them): an option given as a list becomes the field's kind of value (a tuple, or a dict of
    the list's pairs)."""
    given = {f.name: _as_field(f, getattr(args, f.name)) for f, _ in _options(cls)}
    return cls(**{**given, **values})


def _as_field(f: dataclasses.Field, value: Any) -> Any:
    """A list as field ``f``'s kind of value where that is a tuple or a dict (of the list's
    pairs); anything else as it is."""
    default = _default(f)
    if isinstance(value, list) and isinstance(default, (tuple, dict)):
        return type(default)(value)
    return value


def command_line(prog: str, options: Any, skip: tuple[str, ...] = ()) -> str:
    """The shortest command, ``prog`` and flags, whose options give the values of dataclass
    instance ``options`` (fields in ``skip`` left out): each option whose value is not what the
    parser gives without its flag, in the order of the fields. ``ValueError`` for a value no
    flag gives (None for an option without ``off``)."""
    parts = [prog]
    for f, meta in _options(type(options)):
        value, default = _as_field(f, getattr(options, f.name)), _as_field(f, _cli_default(f, meta))
        flag = _flag(f, meta)
        if f.name in skip or value == default:
            continue
        switch = _switch(f, meta, flag, default)
        if switch is argparse.BooleanOptionalAction:
            parts.append(flag if value else "--no-" + flag[2:])
        elif switch is not None:
            parts.append(flag)
        elif value is None:
            if not meta["off"]:
                raise ValueError(f"{flag} cannot be None on the command line")
            parts.append(meta["off"][0])
        elif isinstance(value, dict):
            parts += [f"{flag} {shlex.quote(f'{k}={json.dumps(v)}')}" for k, v in value.items()]
        elif isinstance(value, tuple):
            parts.append(" ".join([flag, *(shlex.quote(str(v)) for v in value)]))
        else:
            parts.append(f"{flag} {shlex.quote(str(value))}")
    return " ".join(parts)
