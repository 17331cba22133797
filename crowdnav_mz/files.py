"""Replacing a file atomically: the one way the suite writes checkpoints, logs it rewrites,
results and figures (:func:`write_json_atomic` for JSON results).

:func:`write_atomically` writes to a temporary file in the target's directory, flushes it to
disk and renames it over the target, so a reader, or a run killed half-way, only ever sees the
old file or the new one. Permissions: a file that already exists keeps its own; a new one gets
what any file the process creates gets (mode 0o666 less the umask, applied by the kernel when the
temporary file is created) — nothing reads or changes the process-wide umask, which would race
with other threads creating files. Temporary files are named ``.<name>.<random>.tmp``; one left
by a killed write is removed when its run resumes
(:func:`crowdnav_mz.runs.remove_stale_temporaries`).
"""

from __future__ import annotations

import io
import json
import os
import secrets
import stat
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO

TEMP_SUFFIX = ".tmp"


class FileWriteError(OSError):
    """A file could not be written (the disk is full, the directory is read-only, …); the
    message names the file, and the target is left as it was."""


def write_atomically(path: str | os.PathLike, write: Callable[[BinaryIO], None],
                     what: str = "") -> None:
    """Replace ``path`` with what ``write(file)`` writes to a binary file (see the module
    docstring). Any error leaves ``path`` as it was and removes the temporary file; an
    ``OSError`` — and a ``RuntimeError``, which is how ``torch.save`` reports a failed write —
    becomes :class:`FileWriteError` naming ``path`` (``what`` is added to the message)."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        keep_mode = stat.S_IMODE(path.stat().st_mode) if path.is_file() else None
        fd, tmp = _create_temporary(path)
    except OSError as exc:
        raise FileWriteError(f"cannot write {str(path)!r}{what}: {exc.strerror or exc}") from exc
    try:
        os.close(fd)
        with open(tmp, "wb") as file:              # by name: ``file.name`` is the path
            write(file)
            file.flush()
            os.fsync(file.fileno())
        if keep_mode is not None:
            os.chmod(tmp, keep_mode)
        os.replace(tmp, path)
    except (OSError, RuntimeError) as exc:
        _remove(tmp)
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else first_line(exc)
        raise FileWriteError(f"cannot write {str(path)!r}{what} (is the disk full?): {reason}") from exc
    except BaseException:
        _remove(tmp)
        raise


def _create_temporary(path: Path) -> tuple[int, Path]:
    """A new file beside ``path`` opened for writing, created with mode 0o666 (the kernel applies
    the umask), under a name no other file has."""
    for _ in range(100):
        tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}{TEMP_SUFFIX}")
        try:
            return os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666), tmp
        except FileExistsError:
            continue
    raise FileExistsError(f"no free temporary name beside {str(path)!r}")


def _remove(tmp: Path) -> None:
    try:
        os.unlink(tmp)
    except FileNotFoundError:
        pass


def first_line(exc: BaseException) -> str:
    """An exception's message as one line of at most 160 characters (its first line)."""
    text = str(exc).strip().splitlines()
    line = text[0] if text else type(exc).__name__
    return line if len(line) <= 160 else line[:157] + "..."


def write_json_atomic(path: str | os.PathLike, data: Any) -> None:
    """``data`` as indented JSON, written atomically (:func:`write_atomically`); numpy scalars
    become plain numbers and anything else json cannot encode its text."""
    text = json.dumps(data, indent=1, default=_json_default)
    write_atomically(path, lambda file: file.write(text.encode("utf-8")))


def _json_default(x: Any) -> Any:
    """Numpy scalars and anything else json cannot encode become plain values or text."""
    if hasattr(x, "item"):
        return x.item()
    return str(x)


def write_png(fig, path: str | os.PathLike) -> None:
    """Render a matplotlib figure as a PNG (Agg, the figure's own dpi) and write it atomically."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=fig.dpi)
    write_atomically(path, lambda file: file.write(buffer.getvalue()))
