"""Draw an episode of a trained robot:
``python -m crowdnav_mz.render --checkpoint PATH --scenario S --seed K --out FILE.gif|.mp4``.

Each frame shows the robot (gold, with its heading), its goal (red star), the humans coloured by
the robot's attention to them *relative to its attention to itself* (grey: none; red: as much as
it pays itself, or more) — the robot's row of the first graph-attention layer — their last
positions as fading trails, the walls, the obstacle edges a robot with wall nodes sees (a
diamond at each edge's closest point, joined to the robot, in the same colours of its attention
to that node), and in a panel the hyperbolic radius of the robot's
embedding (``--radius``: :mod:`crowdnav_mz.radius_study`) over the whole episode with the current step marked: the
paper's first figure, for any episode. The episode is a test-split episode (``--seed``), crowd
``--humans`` (default: the scenario's).

``.gif`` is written with Pillow; ``.mp4`` needs an ``ffmpeg`` executable on ``PATH`` (frames are
piped to it; H.264, yuv420p) and says so if there is none; ``.png`` writes the one frame of step
``--frame`` (default: the episode's middle step).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

from crowdnav_mz.cli import USER_ERRORS, CommandParser, fail

TRAIL_STEPS = 8
LOW, HIGH = np.array([0.82, 0.82, 0.82]), np.array([0.85, 0.1, 0.1])


def attention_colors(weights: np.ndarray) -> np.ndarray:
    """RGB ``(n, 3)`` in ``[0, 1]`` for the humans from the robot's attention row ``(1 + n,)``
    (entry 0: itself): ``min(1, a_i / a_0)`` blends grey into red."""
    w = np.asarray(weights, dtype=np.float64)
    rel = np.clip(w[1:] / max(float(w[0]), 1e-12), 0.0, 1.0)
    return LOW + rel[:, None] * (HIGH - LOW)


def record_episode(robot, scenario: Any = "complex", humans: Any = None, seed: int = 0,
                   split: str = "test", radius: str | None = None) -> dict[str, Any]:
    """Run one episode and keep what the frames need, per step (initial state included);
    ``radius`` names the embedding whose radius the panel traces (default
    :data:`crowdnav_mz.radius_study.DEFAULT_RADIUS`; :data:`~crowdnav_mz.agents.networks.RADIUS_DEFINITIONS`
    but ``curiosity``)."""
    from crowdnav_mz.radius_study import DEFAULT_RADIUS
    from crowdnav_mz.agents.networks import HyperPlannerHead, radius_and_attention
    from crowdnav_mz.wrappers import RobotEnv

    q = robot.learner.q
    hyperbolic = isinstance(q.head, HyperPlannerHead)
    radius_of = DEFAULT_RADIUS if radius is None else radius
    env = RobotEnv(scenario, humans=humans, split=split, robot__kinematics="unicycle")
    robot.bind(env.env)
    obs, _ = env.reset(seed=seed)
    robot.reset(seed)
    w = env.env.world
    steps: list[dict[str, Any]] = []
    event = "running"
    try:
        while True:
            radius, att = radius_and_attention(q, obs, radius_of)
            n = env.env.n_humans
            steps.append({"positions": w.position.copy(), "heading": float(w.heading[0]),
                          "human_goals": env.env.human_goals.copy(), "attention": att[:1 + n],
                          "radius": radius, "time_s": env.env.time_s,
                          **_seen_walls(env.env, obs, att)})
            if event != "running":
                break
            obs, _, term, trunc, info = env.step(robot.act(obs))
            if term or trunc:
                event = info["event"]
    finally:
        env.close()
    return {"steps": steps, "event": event, "radii": w.radius.copy(),
            "robot_goal": env.env.robot_goal.copy(), "obstacles": list(w.obstacles),
            "scenario": env.scenario, "hyperbolic": hyperbolic, "radius_of": radius_of}


def _seen_walls(env: Any, obs: np.ndarray, att: np.ndarray) -> dict[str, np.ndarray]:
    """The world points of the robot's valid wall nodes and its attention to them relative to
    itself (empty without wall nodes)."""
    from crowdnav_mz.spaces import W_MASK, W_POS, WALL_DIM, robot_obs_dim

    if not env.wall_nodes:
        return {"wall_points": np.zeros((0, 2)), "wall_attention": np.zeros(0)}
    nodes = obs[robot_obs_dim(env.n_humans):].reshape(env.wall_nodes, WALL_DIM)
    valid = nodes[:, W_MASK] > 0.5
    origin, angle = env.robot_frame()
    c, s = np.cos(angle), np.sin(angle)
    p = nodes[valid][:, W_POS].astype(np.float64)
    world = origin + np.stack([p[:, 0] * c - p[:, 1] * s, p[:, 0] * s + p[:, 1] * c], 1)
    rel = att[1 + env.n_humans:][valid] / max(float(att[0]), 1e-12)
    return {"wall_points": world, "wall_attention": rel}


def frames(ep: dict[str, Any], label: str = "") -> list[np.ndarray]:
    """One frame per recorded step."""
    from crowdnav_mz.env import view_extent
    from crowdnav_mz.rendering import draw_frame

    steps = ep["steps"]
    radius = np.array([s["radius"] for s in steps])
    pos = np.array([s["positions"] for s in steps])
    out = []
    for k, s in enumerate(steps):
        trail = pos[max(0, k - TRAIL_STEPS):k + 1]
        last = k == len(steps) - 1
        out.append(draw_frame(
            positions=s["positions"], radii=ep["radii"], robot_index=0, robot_heading=s["heading"],
            robot_goal=ep["robot_goal"],
            human_goals=np.vstack([ep["robot_goal"][None], s["human_goals"]]),
            trails=trail if len(trail) > 1 else None,
            colors=np.vstack([[0.0, 0.0, 0.0], attention_colors(s["attention"])]),
            obstacles=ep["obstacles"], extent_m=view_extent(ep["scenario"]),
            text=(f"{ep['scenario'].name}  {label}  t = {s['time_s']:.2f} s",
                  f"self-attention {s['attention'][0]:.2f}" + (f"   {ep['event']}" if last else "")),
            inset={"values": radius, "current": k,
                   "label": ("hyperbolic radius" if ep["hyperbolic"] else "embedding norm")
                            + f" ({ep['radius_of']})"},
            wall_points=s.get("wall_points"),
            wall_colors=(LOW + np.clip(s["wall_attention"], 0, 1)[:, None] * (HIGH - LOW)
                         if "wall_attention" in s else None)))
    return out


def write_mp4(images: list[np.ndarray], path: str | os.PathLike, fps: float = 4) -> None:
    """Pipe frames to ``ffmpeg`` (H.264); a clear error when it is not installed."""
    exe = shutil.which("ffmpeg")
    if exe is None:
        raise ValueError("writing .mp4 needs an ffmpeg executable on PATH (none found); write a"
                         " .gif instead, or install ffmpeg")
    h, w = images[0].shape[:2]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.mp4")
    cmd = [exe, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}",
           "-r", str(fps), "-i", "-", "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-c:v", "libx264",
           "-pix_fmt", "yuv420p", str(tmp)]
    proc = subprocess.run(cmd, input=b"".join(np.ascontiguousarray(f).tobytes() for f in images),
                          capture_output=True)
    if proc.returncode != 0:
        if tmp.exists():
            tmp.unlink()
        raise ValueError(f"ffmpeg failed: {proc.stderr.decode(errors='replace')[-500:]}")
    os.replace(tmp, path)


def main(argv: list[str] | None = None) -> int:
    p = CommandParser(prog="python -m crowdnav_mz.render", description=__doc__.split("\n")[0])
    p.add_argument("--checkpoint", required=True, help="a trained robot (best.pt / last.pt)")
    p.add_argument("--scenario", default="complex")
    p.add_argument("--humans", default=None, help="crowd model (default: the scenario's)")
    p.add_argument("--seed", type=int, default=0, help="test-split episode seed")
    p.add_argument("--out", required=True, help="FILE.gif, FILE.mp4 or FILE.png (one frame)")
    p.add_argument("--frame", type=int, default=None,
                   help="the step a .png shows (default: the middle of the episode)")
    p.add_argument("--fps", type=float, default=4.0, help="frames per second (default 4: real time)")
    p.add_argument("--device", default="auto", help="where the robot's planner runs: auto (a"
                   " CUDA GPU when torch sees one, else the CPU), cpu, cuda or cuda:N")
    p.add_argument("--radius", default=None, choices=["head", "state", "input", "hidden"],
                   help="whose radius the panel traces (default: analyze radius's; see"
                        " crowdnav_mz.radius_study)")
    a = p.parse_args(argv)
    suffix = Path(a.out).suffix.lower()
    if suffix not in (".gif", ".mp4", ".png"):
        p.error(f"--out must end in .gif, .mp4 or .png, got {a.out!r}")
    if a.frame is not None and (suffix != ".png" or a.frame < 0):
        p.error("--frame needs --out FILE.png and a step >= 0")
    if a.seed < 0:
        p.error(f"--seed must be >= 0, got {a.seed}")
    if not a.fps > 0:
        p.error(f"--fps must be > 0, got {a.fps}")
    try:
        from crowdnav_mz.agents.checkpoint import load_robot
        from crowdnav_mz.agents.device import resolve_device
        from crowdnav_mz.rendering import write_gif

        robot = load_robot(a.checkpoint, threads=1, device=resolve_device(a.device))
        ep = record_episode(robot, a.scenario, a.humans, a.seed, radius=a.radius)
        images = frames(ep, f"seed {a.seed}")
        if suffix == ".png":
            k = len(images) // 2 if a.frame is None else a.frame
            if k >= len(images):
                raise ValueError(f"--frame {k}: the episode has {len(images)} frames (0 to"
                                 f" {len(images) - 1})")
            from PIL import Image

            from crowdnav_mz.files import write_atomically

            write_atomically(a.out, lambda f: Image.fromarray(images[k]).save(f, format="PNG"))
            images = [images[k]]
        elif suffix == ".gif":
            write_gif(images, a.out, fps=a.fps)
        else:
            write_mp4(images, a.out, fps=a.fps)
    except USER_ERRORS as exc:
        fail(p, exc)
    print(f"wrote {a.out}: {len(images)} frames, {ep['event']}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
