"""Training logs: TensorBoard event files (written by tensorboardX) and CSV files.

The trainer logs scalars under fixed namespaces (``charts/``, ``losses/``, ``val/``) to both a
TensorBoard event file (:class:`TensorBoardWriter`, a thin wrapper of
``tensorboardX.SummaryWriter``) and a CSV file (:class:`CSVLogger`). The ``tensorboard`` package
is only needed to *view* the logs.

Event files
-----------
Standard TensorBoard event files, named
``events.out.tfevents.<seconds>.<host>.<nanoseconds>.<pid><filename_suffix>``. TensorBoard reads
the files of a directory in name order, and the nanoseconds order two files started within the
same second too. Files written by earlier versions of this module are standard event files as
well, and TensorBoard reads them alike.

CSV files
---------
One header row, then one row per :meth:`CSVLogger.log` call, flushed at once, so a crashed run
leaves every row it logged. To resume a run from a checkpoint, drop the rows logged after it with
:func:`truncate_csv_after`, then reopen the file with ``CSVLogger(path, append=True)``.

Resuming a run
--------------
A resumed run (:mod:`crowdnav_mz.runs`) opens its writer with ``purge_step`` = the first step it
logs (its checkpoint's step + 1): its event file starts with a ``SessionLog.START`` event at that
step, and TensorBoard hides the events at that step and later ones that it read before in the
directory — what the killed run logged after its last checkpoint, which the resumed run logs
again. Nothing is rewritten. (TensorBoard's Rust data server, its default loader, skips
``SessionLog`` events, but drops a series' points from a step on as soon as a later file logs
that step again, which the resumed run does for every series it logs.)
"""

from __future__ import annotations

import csv
import io
import logging
import os
import time
from pathlib import Path
from typing import Any, Mapping

from crowdnav_mz.files import write_atomically

__all__ = ["TensorBoardWriter", "CSVLogger", "truncate_csv_after"]

# --- TensorBoard event files -----------------------------------------------------------------


class TensorBoardWriter:
    """Write scalars to a new TensorBoard event file in ``log_dir`` (``tensorboardX.SummaryWriter``).

    ``filename_suffix`` ends the file's name (module docstring). ``purge_step``, for a resumed
    run, is the first step it logs: TensorBoard then hides the events at that step and later
    ones in the directory's earlier files (module docstring, *Resuming a run*).

    The writer's thread writes each event to the file at the latest ``flush_secs`` after it is
    logged, so TensorBoard shows a running job's curves; :meth:`flush` writes out what the thread
    has taken, :meth:`close` every event logged. Values are stored as float32 (TensorBoard's
    ``simple_value``); NaN and ±inf are kept.
    """

    def __init__(self, log_dir: str | os.PathLike, filename_suffix: str = "", *,
                 flush_secs: float = 10.0, purge_step: int | None = None) -> None:
        from tensorboardX import SummaryWriter

        # tensorboardX warns of every NaN it is given; the losses before the first update are NaN.
        logging.getLogger("tensorboardX.x2num").setLevel(logging.ERROR)
        self.log_dir = Path(log_dir)
        self.flush_secs = flush_secs
        self._closed = False
        self._writer = SummaryWriter(
            str(self.log_dir), purge_step=purge_step, flush_secs=flush_secs,
            filename_suffix=f".{time.time_ns()}.{os.getpid()}{filename_suffix}")

    def add_scalar(self, tag: str, value: float, step: int, wall_time: float | None = None) -> None:
        """Log one scalar ``value`` under ``tag`` at ``step`` (``wall_time``: now by default)."""
        self.add_scalars({tag: value}, step, wall_time)

    def add_scalars(self, values: Mapping[str, float], step: int, wall_time: float | None = None) -> None:
        """Log several scalars, ``{tag: value}``, at one ``step`` and one wall time."""
        if self._closed:  # SummaryWriter would open a new file, and purge again
            raise ValueError(f"the TensorBoard writer of {self.log_dir} is closed")
        wall_time = time.time() if wall_time is None else float(wall_time)
        for tag, value in values.items():
            self._writer.add_scalar(tag, float(value), int(step), wall_time)

    def flush(self) -> None:
        """Write the events the writer's thread holds to the file."""
        self._writer.flush()

    def close(self) -> None:
        """Write every event logged and close the file; closing again does nothing."""
        self._writer.close()
        self._closed = True

    def __enter__(self) -> TensorBoardWriter:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


# --- CSV -------------------------------------------------------------------------------------

_CSV_FORMAT = {"lineterminator": "\n"}


def _read_header(path: Path) -> list[str] | None:
    """The header row of the CSV file at ``path``; None when it is missing or empty."""
    if not path.exists():
        return None
    with open(path, newline="", encoding="utf-8") as file:
        return next(csv.reader(file), None)


class CSVLogger:
    """Write rows to a CSV file, one header row first, each row flushed as it is logged.

    ``fieldnames`` fixes the columns; without it they are the keys of the first row logged.
    ``append=False`` starts a new file (replacing any file at ``path``). ``append=True``, for a
    resumed run, keeps the rows already in the file and reuses its header: ``fieldnames``, when
    given, must name the same columns (in any order) or ``ValueError`` names the difference. If
    the file is missing or empty, ``append=True`` starts it as ``append=False`` would.
    """

    def __init__(self, path: str | os.PathLike, fieldnames: list[str] | None = None,
                 append: bool = False) -> None:
        self.path = Path(path)
        if fieldnames is not None and len(set(fieldnames)) != len(fieldnames):
            raise ValueError(f"{self.path}: repeated field names in {fieldnames}")
        header = _read_header(self.path) if append else None
        if header is not None and fieldnames is not None and set(header) != set(fieldnames):
            missing = [name for name in fieldnames if name not in header]
            extra = [name for name in header if name not in fieldnames]
            raise ValueError(f"{self.path}: header {header} does not match fieldnames {fieldnames} "
                             f"(not in the file: {missing}; only in the file: {extra})")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if header is not None:
            self.fieldnames: list[str] | None = header
            self._file = open(self.path, "a", newline="", encoding="utf-8")
            if not _ends_with_newline(self.path):  # keep a last line a crash left unfinished apart
                self._file.write("\n")
        else:
            self.fieldnames = list(fieldnames) if fieldnames is not None else None
            self._file = open(self.path, "w", newline="", encoding="utf-8")
        self._writer: csv.DictWriter | None = None
        if self.fieldnames is not None:
            self._start_writer(write_header=header is None)

    def _start_writer(self, write_header: bool) -> None:
        self._writer = csv.DictWriter(self._file, fieldnames=self.fieldnames, **_CSV_FORMAT)
        if write_header:
            self._writer.writeheader()
            self._file.flush()

    def log(self, row: Mapping[str, Any]) -> None:
        """Write one row and flush it; columns it lacks are left empty, unknown keys are errors."""
        if self._file.closed:
            raise ValueError(f"{self.path} is closed")
        if self._writer is None:
            self.fieldnames = list(row)
            self._start_writer(write_header=True)
        unknown = [key for key in row if key not in self.fieldnames]
        if unknown:
            raise ValueError(f"{self.path}: unknown keys {unknown} (columns: {self.fieldnames})")
        self._writer.writerow(row)
        self._file.flush()

    def close(self) -> None:
        """Close the file; closing again does nothing."""
        self._file.close()

    def __enter__(self) -> CSVLogger:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def _ends_with_newline(path: Path) -> bool:
    with open(path, "rb") as file:
        file.seek(0, os.SEEK_END)
        if file.tell() == 0:
            return True
        file.seek(-1, os.SEEK_END)
        return file.read(1) == b"\n"


def truncate_csv_after(path: str | os.PathLike, column: str, last_value: float) -> None:
    """Drop the rows whose ``column`` is greater than ``last_value``, keeping header and order.

    For ``--resume``: the rows logged after the last checkpoint are dropped before logging
    resumes. The file is rewritten atomically (a temporary file in the same directory, then
    ``os.replace``). A missing ``column``, or a row whose ``column`` is empty or not a number,
    raises ``ValueError`` and leaves the file untouched.
    """
    path = Path(path)
    with open(path, newline="", encoding="utf-8") as file:
        rows = list(csv.reader(file))
    if not rows:
        return
    header, body = rows[0], rows[1:]
    if column not in header:
        raise ValueError(f"{path}: no column {column!r} in header {header}")
    index = header.index(column)
    kept = []
    for line, row in enumerate(body, start=2):
        if not row:  # a blank line
            continue
        try:
            value = float(row[index])
        except (IndexError, ValueError):
            cell = row[index] if index < len(row) else None
            raise ValueError(f"{path}: line {line} has no number in {column!r}: {cell!r}") from None
        if not value > last_value:
            kept.append(row)
    text = io.StringIO(newline="")
    writer = csv.writer(text, **_CSV_FORMAT)
    writer.writerow(header)
    writer.writerows(kept)
    content = text.getvalue().encode("utf-8")
    write_atomically(path, lambda file: file.write(content))
