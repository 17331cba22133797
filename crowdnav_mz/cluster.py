"""Running the suite's blocks of work on Ray: ``evaluate --ray``, ``study embedding --ray``.

Ray is an optional extra (``pip install -e ".[ray]"``); nothing here imports it until a command
asks for it, and a missing Ray is one line of error naming the extra.

:func:`ray_session` is the context a command runs in: with no address (``--ray`` alone) it starts
a local Ray instance on this machine (``num_cpus`` of them, default all) and shuts it down at the
end; with an address (``auto``, ``ray://host:port``, ``host:port``) it joins that cluster and
leaves it running. Inside a session that this process already holds (``ray.is_initialized()``),
it neither starts nor stops anything. A local instance runs its workers at the user's priority
(``RAY_worker_niceness=0`` unless set: Ray's default, 15, starves them beside any other work).

:func:`run_tasks` runs a list of calls of one picklable function as Ray tasks and returns their
results *in the order given*, whatever order they finish in: the same results as running them
one after the other, which is what makes ``evaluate --ray`` give the records of ``--workers 1``
episode for episode. A task that fails (an exception in it, or its worker process dying) is
reported on stderr with what it was running and submitted again, up to ``retries`` times; one
that still fails raises :class:`TaskFailed` naming it. No result is ever dropped.

Every node of a cluster needs the suite installed (the same version), since a task imports
:mod:`crowdnav_mz` where it runs; the objects sent (robots, crowd models) are pickled as for
``--workers``.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Callable, Iterator, Sequence
from typing import Any

RAY_EXTRA = 'pip install -e ".[ray]"'
LOCAL = "local"
"""The address that means: start a local Ray instance (``--ray`` without a value)."""


class TaskFailed(RuntimeError):
    """A Ray task that failed every time it was run."""


def import_ray():
    """Ray, or a ``ValueError`` (a user error: the command's one line) saying how to install it."""
    try:
        import ray
    except ImportError as exc:
        raise ValueError(f"--ray needs Ray, an optional extra: {RAY_EXTRA} ({exc})") from None
    return ray


def add_ray_options(parser: Any, default: str | None = None, what: str = "the blocks of episodes") -> None:
    """Add ``--ray [ADDRESS]`` and ``--ray-cpus N`` to an argparse parser (``default``: the
    address when ``--ray`` is not given; None leaves Ray out)."""
    parser.add_argument("--ray", nargs="?", const=LOCAL, default=default, metavar="ADDRESS",
                        help=f"run {what} on Ray: alone, on a local Ray instance; with auto or"
                             " ray://host:port, on that cluster"
                             + (f" (default {default})" if default else ""))
    parser.add_argument("--ray-cpus", type=int, default=None,
                        help="with a local Ray instance: its CPUs (default: all)")


def ray_option_error(ray: str | None, ray_cpus: int | None, workers: int = 1) -> str | None:
    """What is wrong with a command's ``--ray`` / ``--ray-cpus`` / ``--workers``, or None."""
    if ray is not None and workers > 1:
        return "--ray and --workers > 1 do not combine: Ray places the blocks itself"
    if ray_cpus is not None and ray != LOCAL:
        return "--ray-cpus sizes a local Ray instance: give it with --ray alone"
    return None


def check_address(address: str | None) -> str | None:
    """``None`` for a local instance, else the address as given; an empty one is refused."""
    if address is None or address == LOCAL:
        return None
    if not isinstance(address, str) or not address.strip():
        raise ValueError(f"--ray address must be 'auto', 'ray://host:port' or 'host:port', got {address!r}")
    return address.strip()


@contextlib.contextmanager
def ray_session(address: str | None = None, num_cpus: int | None = None) -> Iterator[Any]:
    """Connect to Ray for the duration of the block (see the module's docstring); yields ``ray``."""
    address = check_address(address)
    if num_cpus is not None and (isinstance(num_cpus, bool) or not isinstance(num_cpus, int)
                                 or num_cpus < 1):
        raise ValueError(f"--ray-cpus must be a positive integer, got {num_cpus!r}")
    if address is not None and num_cpus is not None:
        raise ValueError("--ray-cpus sizes a local Ray instance; a cluster (--ray ADDRESS) has its own")
    ray = import_ray()
    if ray.is_initialized():
        yield ray
        return
    kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": True,
                              "configure_logging": False}
    if address is None:
        kwargs["num_cpus"] = num_cpus or os.cpu_count() or 1
        # Ray runs its workers at niceness 15 by default: on a machine that does anything else they
        # then get a fraction of a core (a training beside them made them 20x slower here).
        os.environ.setdefault("RAY_worker_niceness", "0")
    else:
        kwargs["address"] = address
    try:
        ray.init(**kwargs)
    except ConnectionError as exc:
        raise ValueError(f"--ray {address}: cannot connect to a Ray cluster there ({exc})") from None
    try:
        yield ray
    finally:
        ray.shutdown()


def cluster_cpus() -> int:
    """CPUs of the Ray cluster this process is connected to (1 when it reports none)."""
    ray = import_ray()
    return max(1, int(ray.cluster_resources().get("CPU", 1)))


def run_tasks(fn: Callable[..., Any], calls: Sequence[tuple], describe: Callable[[tuple], str],
              done: Callable[[int, Any], None] | None = None, retries: int = 2,
              shared: dict[str, Any] | None = None, report: Callable[[str], None] | None = None
              ) -> list[Any]:
    """``[fn(*call, **shared) for call in calls]``, each call a Ray task (see the module's docstring).

    ``shared`` keyword arguments are put in Ray's object store once and passed to every task (a
    robot's networks are sent once, not once per block). ``done(i, result)`` is called for each
    call in order as soon as it and every call before it have finished (a progress bar's update).
    ``describe(call)`` names a call in failure reports, which go to ``report`` (default: stderr).
    """
    if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
        raise ValueError(f"retries must be a non-negative integer, got {retries!r}")
    ray = import_ray()
    report = report or (lambda msg: print(msg, file=sys.stderr, flush=True))
    shared_refs = {k: ray.put(v) for k, v in (shared or {}).items()}
    # Ray's own retries are off: this loop retries, so that every failure is reported.
    task = ray.remote(num_cpus=1, max_retries=0, retry_exceptions=False)(_call)
    pending = {task.remote(fn, call, shared_refs): (i, 0) for i, call in enumerate(calls)}
    results: dict[int, Any] = {}
    next_done = 0
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            ref = ready[0]
            i, attempt = pending.pop(ref)
            try:
                results[i] = ray.get(ref)
            except (ray.exceptions.RayTaskError, ray.exceptions.RayError) as exc:
                what = describe(calls[i])
                cause = _short(exc)
                if attempt >= retries:
                    raise TaskFailed(f"Ray task {what} failed {attempt + 1} time(s); last: {cause}") from None
                report(f"crowdnav-mz: Ray task {what} failed ({cause}); running it again"
                       f" (retry {attempt + 1} of {retries})")
                pending[task.remote(fn, calls[i], shared_refs)] = (i, attempt + 1)
                continue
            while next_done in results and done is not None:
                done(next_done, results[next_done])
                next_done += 1
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
    return [results[i] for i in range(len(calls))]


def _call(fn: Callable[..., Any], call: tuple, shared: dict[str, Any]) -> Any:
    """Task body: the shared object refs arrive resolved only at top level, so get them here."""
    import ray

    return fn(*call, **{k: ray.get(v) for k, v in shared.items()})


def _short(exc: BaseException) -> str:
    """One line for a task's failure: its innermost exception's type and message."""
    cause = getattr(exc, "cause", None)
    if isinstance(cause, BaseException):
        return f"{type(cause).__name__}: {cause}".splitlines()[0][:300]
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[-1] if text else ''}"[:300]
