"""Do test episodes depend on the CPU? The same episodes played under emulated other CPUs.

Rerun: ``python benchmarks/cross_cpu.py [--episodes 30] [--out results.json]``

One machine can act as several: environment variables make numba compile for another CPU
(``NUMBA_CPU_NAME``), keep numpy off its AVX-512 / AVX2 loops (``NPY_DISABLE_CPU_FEATURES``),
pick OpenBLAS's kernels for older cores (``OPENBLAS_CORETYPE``), keep glibc off its FMA and AVX2
variants of the maths functions (``GLIBC_TUNABLES``) and hold torch's ATen, oneDNN and MKL to a
lower instruction set. For each profile a child process plays the same test episodes — the ORCA
robot among ORCA, social-force and learned crowds on ``complex``, the ORCA robot in ``corridor``,
the shipped ``hyp2nav-e2-complex`` among ORCA humans — and the parent compares every agent's
position at every step with the same episodes played without any of the variables. Prints a JSON
list: per profile and kind of episode, the episodes that differ at all, the largest position
difference (m), and whether every event and action was the same.

``tests/test_pinned_episodes.py`` holds a few such episodes to 1e-9 m on whatever machine runs
the tests; this script is how that tolerance was chosen.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

CASES = [("orca", "orca", "complex"), ("orca", "social_force", "complex"),
         ("orca", "learned", "complex"), ("orca", "orca", "corridor"),
         ("hyp2nav-e2-complex", "orca", "complex")]
"""(robot, crowd, scenario): the ORCA robot, or a shipped robot by name."""


def _numpy_features(names: list[str]) -> str:
    """The ones of ``names`` that numpy dispatches to on this CPU (it refuses to disable others)."""
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

    return " ".join(n for n in names if n in __cpu_dispatch__ and __cpu_features__.get(n))


def profiles() -> dict[str, dict[str, str]]:
    """Emulated CPUs: environment variables of each profile."""
    no_avx512 = _numpy_features(["X86_V4", "AVX512_ICL", "AVX512_SPR", "AVX512_SKX", "AVX512F"])
    no_avx2 = _numpy_features(["X86_V3", "AVX2", "FMA3"])
    return {
        "numba-generic": {"NUMBA_CPU_NAME": "generic"},
        "glibc-without-fma": {"GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA,-AVX512F"},
        "avx2-machine": {"NUMBA_CPU_NAME": "haswell", "NPY_DISABLE_CPU_FEATURES": no_avx512,
                         "OPENBLAS_CORETYPE": "Haswell", "ATEN_CPU_CAPABILITY": "avx2",
                         "ONEDNN_MAX_CPU_ISA": "AVX2", "MKL_ENABLE_INSTRUCTIONS": "AVX2"},
        "baseline-x86-64": {"NUMBA_CPU_NAME": "generic",
                            "NPY_DISABLE_CPU_FEATURES": f"{no_avx2} {no_avx512}".strip(),
                            "OPENBLAS_CORETYPE": "Prescott", "ATEN_CPU_CAPABILITY": "default",
                            "ONEDNN_MAX_CPU_ISA": "SSE41", "MKL_ENABLE_INSTRUCTIONS": "SSE4_2",
                            "GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA,-AVX512F"},
    }


def play(episodes: int, out: Path) -> None:
    """The child's work: every case's test episodes 0 … episodes − 1, saved to ``out`` (npz)."""
    import torch

    from crowdnav_mz.agents.checkpoint import load_robot
    from crowdnav_mz.evaluation import episode_trajectory, make_robot

    torch.set_num_threads(1)
    arrays = {}
    for robot_name, crowd, scenario in CASES:
        robot = make_robot("orca") if robot_name == "orca" else load_robot(pretrained=robot_name)
        for seed in range(episodes):
            ep = episode_trajectory(robot, scenario, crowd, seed)
            key = f"{robot_name}|{crowd}|{scenario}|{seed}"
            arrays[key + "|positions"] = ep["positions"]
            arrays[key + "|actions"] = np.array([np.asarray(a, dtype=np.float64).ravel()
                                                 for a in ep["actions"]])
            arrays[key + "|event"] = np.array(ep["event"])
    np.savez(out, **arrays)


def _run_child(episodes: int, env_vars: dict[str, str], out: Path) -> dict[str, np.ndarray]:
    env = {**os.environ, **env_vars}
    subprocess.run([sys.executable, __file__, "--child", str(out), "--episodes", str(episodes)],
                   env=env, check=True)
    with np.load(out) as data:
        return {k: data[k] for k in data.files}


def compare(ref: dict[str, np.ndarray], other: dict[str, np.ndarray], episodes: int) -> list[dict]:
    rows = []
    for robot_name, crowd, scenario in CASES:
        differ, worst, same_events = 0, 0.0, True
        for seed in range(episodes):
            key = f"{robot_name}|{crowd}|{scenario}|{seed}"
            a, b = ref[key + "|positions"], other[key + "|positions"]
            same = (a.shape == b.shape and str(ref[key + "|event"]) == str(other[key + "|event"])
                    and np.array_equal(ref[key + "|actions"].shape, other[key + "|actions"].shape))
            if not same:
                same_events = False
                differ += 1
                continue
            gap = float(np.abs(a - b).max())
            differ += gap > 0
            worst = max(worst, gap)
            if robot_name != "orca":                      # discrete actions: exactly the same
                same_events &= bool(np.array_equal(ref[key + "|actions"], other[key + "|actions"]))
        rows.append({"robot": robot_name, "crowd": crowd, "scenario": scenario,
                     "episodes": episodes, "episodes_differing": differ,
                     "max_position_difference_m": worst, "same_events_and_actions": same_events})
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--episodes", type=int, default=30, help="test episodes of each kind")
    p.add_argument("--out", default=None, help="also write the JSON here")
    p.add_argument("--child", default=None, help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.child:
        play(a.episodes, Path(a.child))
        return 0
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        ref = _run_child(a.episodes, {}, Path(tmp) / "host.npz")
        for name, env_vars in profiles().items():
            other = _run_child(a.episodes, env_vars, Path(tmp) / f"{name}.npz")
            for row in compare(ref, other, a.episodes):
                results.append({"profile": name, **row, "environment": env_vars})
    text = json.dumps(results, indent=1)
    print(text)
    if a.out:
        Path(a.out).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
