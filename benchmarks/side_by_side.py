"""The speed benchmarks of this tree and of an earlier commit, side by side in one run.

Rerun: ``python benchmarks/side_by_side.py --rev 0ab302d [--rounds 3] [--steps 5000]
[--repeats 500] [--benchmarks env_throughput,decision_latency] [--out results.json]``

Installs ``--rev`` (``git archive``) into a throw-away virtual environment that shares this
interpreter's packages, then runs ``benchmarks/env_throughput.py`` and
``benchmarks/decision_latency.py`` — each tree its own copy of the script, against its own
package — alternately, ``--rounds`` times, so both see the same load on a shared machine. Prints a
JSON list: per record (scenario and crowd, or model and crowd size) the median over the rounds
of each tree and ``ratio`` = this tree's time over the earlier commit's (below 1: faster now).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BENCHMARKS = {
    # script, extra arguments, the key of a record, the time it reports (lower is better)
    "env_throughput": (lambda a: ["--steps", str(a.steps), "--crowds", a.crowds],
                       lambda r: (r["kind"], r["scenario"], r["crowd"]),
                       lambda r: 1e6 / r["steps_per_s"]),
    "decision_latency": (lambda a: ["--repeats", str(a.repeats)],
                         lambda r: ("decision", r["model"], r["humans"]),
                         lambda r: r["median_ms"]),
}


def install(rev: str, where: Path) -> Path:
    """The interpreter of a virtual environment holding commit ``rev`` of this repository."""
    tree = where / "tree"
    tree.mkdir()
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev], check=True,
                             capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(tree)], input=archive, check=True)
    venv = where / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", str(venv)], check=True)
    python = venv / "bin" / "python"
    subprocess.run([str(python), "-m", "pip", "install", "-q", "--no-deps", str(tree)], check=True)
    return python


def run(python: Path, script: Path, args: list[str], out: Path, cwd: Path) -> list[dict]:
    subprocess.run([str(python), str(script), *args, "--out", str(out)], check=True, cwd=cwd,
                   stdout=subprocess.DEVNULL)
    return [r for r in json.loads(out.read_text()) if r.get("kind") != "meta"]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--rev", required=True, help="the earlier commit to compare with")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--steps", type=int, default=5000, help="env_throughput --steps")
    p.add_argument("--crowds", default="orca,social_force,learned", help="env_throughput --crowds")
    p.add_argument("--repeats", type=int, default=500, help="decision_latency --repeats")
    p.add_argument("--benchmarks", default=",".join(BENCHMARKS), help="which, comma-separated")
    p.add_argument("--out", default=None)
    a = p.parse_args()
    unknown = set(a.benchmarks.split(",")) - set(BENCHMARKS)
    if unknown:
        p.error(f"unknown benchmark(s) {', '.join(sorted(unknown))}; known: {', '.join(BENCHMARKS)}")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        trees = {"before": (install(a.rev, tmp), tmp / "tree"), "now": (Path(sys.executable), ROOT)}
        times: dict[tuple, dict[str, list[float]]] = {}
        for k in range(a.rounds):
            for name in a.benchmarks.split(","):
                extra, key, value = BENCHMARKS[name]
                for tree, (python, root) in trees.items():
                    out = tmp / f"{name}-{tree}-{k}.json"
                    for r in run(python, root / "benchmarks" / f"{name}.py", extra(a), out, tmp):
                        times.setdefault(key(r), {"before": [], "now": []})[tree].append(value(r))
    records = []
    for key, t in times.items():
        before, now = statistics.median(t["before"]), statistics.median(t["now"])
        unit = "ms" if key[0] == "decision" else "us"
        records.append({"record": list(key), f"before_{unit}": before, f"now_{unit}": now,
                        "ratio": now / before, "rounds": len(t["now"]), "rev": a.rev})
    text = json.dumps(records, indent=1)
    print(text)
    if a.out:
        Path(a.out).write_text(text)


if __name__ == "__main__":
    main()
