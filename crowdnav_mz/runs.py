"""The run scaffold every trainer stands on: its directory, resume, logs and checkpoints.

A trainer makes a :class:`Run` for its ``--out`` (:func:`prepare_run_dir`), reads the training
state of ``--resume`` with :meth:`Run.load`, opens its logs with :meth:`Run.begin` (how a resumed
run logs each step once: :mod:`crowdnav_mz.runlog`), logs with :meth:`Run.log` and
:meth:`Run.validated`, and writes its files with :meth:`Run.save` and :meth:`Run.checkpoint`.
:func:`train_command` is a trainer's command. The step counter is the trainer's unit — episodes of the robot trainer, updates of the crowd
trainer — and names the CSV column, the resume file's key and the messages.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any, Callable, Mapping

from crowdnav_mz.cli import USER_ERRORS, CommandParser, add_options, fail, options_from_args
from crowdnav_mz.datafiles import KINDS, load_data, save_torch_atomic
from crowdnav_mz.evaluation import progress_bar
from crowdnav_mz.files import write_atomically
from crowdnav_mz.runlog import CSVLogger, TensorBoardWriter, truncate_csv_after

RESUME_FILE = "resume.pt"
KEPT_DIR = "checkpoints"
"""The folder of a run's kept checkpoints (``--keep-checkpoints``), one file per validation."""


def prepare_run_dir(out: str | os.PathLike, resume: bool) -> Path:
    """Create a training run's output directory; a non-empty one without ``resume`` is an error
    (``FileExistsError``), so that a new run never mixes its files with an old one's, and so is
    an ``out`` that names a file. With ``resume``, the temporary files (``*.tmp``) that a write
    killed half-way left in the directory and in its ``tb/`` are removed
    (:func:`remove_stale_temporaries`)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"output directory {str(out)!r} is a file, not a directory; choose"
                              " another --out")
    if out.is_dir() and resume:
        remove_stale_temporaries(out)
    if out.is_dir() and any(out.iterdir()) and not resume:
        raise FileExistsError(f"output directory {str(out)!r} is not empty; pass --resume to continue"
                              " the run in it, or choose another --out")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FileExistsError(f"cannot create output directory {str(out)!r}:"
                              f" {exc.strerror or exc}") from None
    return out


def remove_stale_temporaries(run_dir: str | os.PathLike) -> list[Path]:
    """Remove the ``*.tmp`` files in a run directory and in its ``tb/``: every file of a run is
    written to a temporary file first and renamed over its target, so one still there is what a
    write killed half-way left. Returns the files removed. Call it only while no process writes
    to the run."""
    run_dir = Path(run_dir)
    removed = []
    for folder in (run_dir, run_dir / "tb"):
        if not folder.is_dir():
            continue
        for path in sorted(folder.glob("*.tmp")):           # hidden ones (".train.csv.…") too
            if path.is_file():
                path.unlink()
                removed.append(path)
    return removed


def check_resume_options(saved: Mapping[str, Any], current: Mapping[str, Any], out: Path,
                         options_key: str | None = None, fallback: str = "other settings") -> None:
    """``ValueError`` naming the options in which a run being resumed (its saved configuration)
    differs from how it is started now; with ``options_key`` the options are
    ``config[options_key]``, and ``fallback`` names the rest of the configuration when only that
    differs."""
    if saved == current:
        return
    a, b = (saved.get(options_key, {}), current.get(options_key, {})) if options_key else (saved, current)
    diff = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
    raise ValueError(f"--resume: the run in {str(out)!r} was started with different options"
                     f" ({', '.join(diff) or fallback}); use the same ones")


class Run:
    """One training run in directory ``out`` (see the module docstring); a context manager that
    closes its logs.

    ``unit`` names the step counter (``"episode"``, ``"update"``), ``total`` the steps the run
    is to reach and ``made`` the verb of the messages (``"trained"``, ``"made"``).
    ``resume_format`` is the kind of its ``resume.pt`` (:data:`crowdnav_mz.datafiles.KINDS`),
    ``run_config`` what it is started with (saved there, and compared on ``--resume`` by the
    trainer) and ``best_key`` the name of the best validation score there. Validation is due
    every ``validate_every`` steps and at the last, a checkpoint also every ``checkpoint_every``
    steps; ``progress`` shows a progress bar."""

    def __init__(self, out: str | os.PathLike, resume: bool, *, unit: str, total: int, made: str,
                 resume_format: str, run_config: Mapping[str, Any], best_key: str,
                 validate_every: int, checkpoint_every: int, progress: bool) -> None:
        self.out = prepare_run_dir(out, resume)
        self.resume, self.progress = resume, progress
        self.unit, self.total, self.made = unit, total, made
        self.resume_format, self.run_config, self.best_key = resume_format, run_config, best_key
        self.validate_every, self.checkpoint_every = validate_every, checkpoint_every
        self.start, self.best = 0, -math.inf
        self.last_validation: dict[str, Any] = {}
        self.train_log: CSVLogger | None = None
        self.val_log: CSVLogger | None = None
        self.tb: TensorBoardWriter | None = None
        self.bar = None
        self._t0 = time.perf_counter()
        self._closing: list[Any] = []

    def __enter__(self) -> Run:
        return self

    def __exit__(self, *exc_info: object) -> None:
        for thing in [self.bar, self.train_log, self.val_log, self.tb, *self._closing]:
            if thing is not None:
                thing.close()

    def close_at_end(self, *things: Any) -> None:
        """Close ``things`` (each with a ``close()``) when the run closes."""
        self._closing.extend(things)

    # --- starting ----------------------------------------------------------------------------

    def load(self) -> dict[str, Any] | None:
        """The training state in ``resume.pt`` when resuming (None for a new run, and, said on
        stderr, for a resumed one that has none yet); ``ValueError`` when it is further on than
        ``total``."""
        path = self.out / RESUME_FILE
        if not self.resume:
            return None
        if not path.exists():
            print(f"--resume: no {path} yet; starting a new run", file=sys.stderr)
            return None
        state = load_data(path, self.resume_format)
        done, units = state[self.unit], f"{self.unit}s"
        if done > self.total:
            raise ValueError(f"--{units} {self.total} is fewer than the {done} {units} the run in"
                             f" {str(self.out)!r} has already {self.made}; give --{units} {done}"
                             " or more to resume it")
        return state

    def begin(self, state: dict[str, Any] | None, train_fields: list[str], val_fields: list[str],
              desc: str) -> None:
        """Go on from the step ``state`` (from :meth:`load`) left off at, or start at 0: drop what
        was logged after it, open the CSV and TensorBoard logs and the progress bar (``desc``),
        and set the clock to the run's wall-clock time so far."""
        wall_before = 0.0
        if state is not None:
            self.start, self.best, wall_before = state[self.unit], state[self.best_key], state["wall_s"]
            truncate_csv_after(self.out / "train.csv", self.unit, self.start)
            truncate_csv_after(self.out / "validation.csv", self.unit, self.start)
            if self.start == self.total:
                print(f"--resume: the run in {str(self.out)!r} has already {self.made} its"
                      f" {self.start} {self.unit}s; nothing to do (a larger --{self.unit}s trains"
                      " on)", file=sys.stderr)
        self.train_log = CSVLogger(self.out / "train.csv", train_fields, append=self.start > 0)
        self.val_log = CSVLogger(self.out / "validation.csv", val_fields, append=self.start > 0)
        # a resumed run's event file hides the steps logged after its checkpoint: they come again
        self.tb = TensorBoardWriter(self.out / "tb", filename_suffix=f".from{self.start}",
                                    purge_step=self.start + 1 if self.resume else None)
        self.bar = progress_bar(self.total, self.progress, desc)
        if self.bar is not None:
            self.bar.update(self.start)
        self._t0 = time.perf_counter() - wall_before

    def write_config(self, config: Mapping[str, Any]) -> None:
        """Write ``config.json`` (indented JSON) atomically."""
        text = json.dumps(config, indent=1)
        write_atomically(self.out / "config.json", lambda file: file.write(text.encode("utf-8")))

    def elapsed(self) -> float:
        """Seconds of the run so far, the stretches before a resume included."""
        return time.perf_counter() - self._t0

    # --- each step ---------------------------------------------------------------------------

    def log(self, row: Mapping[str, Any], scalars: Mapping[str, float],
            postfix: Mapping[str, str]) -> None:
        """Log a step: ``row`` to ``train.csv``, ``scalars`` to TensorBoard at the row's step, and
        the progress bar one step on, showing ``postfix``."""
        self.train_log.log(row)
        self.tb.add_scalars(scalars, row[self.unit])
        if self.bar is not None:
            self.bar.update(1)
            self.bar.set_postfix(**postfix)

    def validation_due(self, done: int) -> bool:
        """Whether to validate after step ``done``."""
        return done % self.validate_every == 0 or done == self.total

    def checkpoint_due(self, done: int) -> bool:
        """Whether to write ``last.pt`` and ``resume.pt`` after step ``done``."""
        return done % self.checkpoint_every == 0 or self.validation_due(done)

    def validated(self, done: int, score: float, metrics: Mapping[str, float], /,
                  **columns: Any) -> bool:
        """Log the validation after step ``done``: ``metrics`` and ``columns`` to
        ``validation.csv`` (with ``best`` and ``wall_s``), ``metrics`` to TensorBoard under
        ``val/``; returns whether ``score`` beats every earlier one (kept as :attr:`best`)."""
        improved = score > self.best
        if improved:
            self.best = score
        self.last_validation = dict(metrics)
        self.val_log.log({self.unit: done, **columns, **metrics, "best": improved,
                          "wall_s": self.elapsed()})
        self.tb.add_scalars({f"val/{k}": v for k, v in metrics.items()}, done)
        return improved

    def save(self, name: str, data: Mapping[str, Any]) -> None:
        """Write ``data`` to file ``name`` of the run atomically (a ``best.pt``, ``last.pt`` or
        a kept ``checkpoints/episode-NNNNN.pt``; its folder is made if need be)."""
        path = self.out / name
        path.parent.mkdir(parents=True, exist_ok=True)
        save_torch_atomic(data, path)

    def checkpoint(self, done: int, state: Mapping[str, Any]) -> None:
        """Write ``resume.pt``: the trainer's ``state`` after step ``done``, with the run's
        configuration, best score and wall-clock time; then flush the TensorBoard log."""
        save_torch_atomic({"format": self.resume_format, "version": KINDS[self.resume_format].version,
                           "run_config": self.run_config, self.unit: done, **state,
                           self.best_key: self.best, "wall_s": self.elapsed()},
                          self.out / RESUME_FILE)
        self.tb.flush()


def train_command(argv: list[str] | None, *, prog: str, description: str, options: type,
                  default_out: Callable[[Any], str], train: Callable[[Any], dict[str, Any]]) -> int:
    """The command of a trainer: parse ``argv`` with the options of dataclass ``options``
    (:func:`crowdnav_mz.cli.add_options`; ``default_out`` of them where ``--out`` is not given),
    run ``train`` on them and print its summary as JSON; a user's error is one line
    (:func:`crowdnav_mz.cli.fail`)."""
    parser = CommandParser(prog=prog, description=description)
    add_options(parser, options)
    args = parser.parse_args(argv)
    try:
        summary = train(options_from_args(options, args, out=args.out or default_out(args)))
    except USER_ERRORS as exc:
        fail(parser, exc)
    print(json.dumps(summary, indent=1, default=str))
    return 0
