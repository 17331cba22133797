"""The contract (crowdnav_mz.spaces) against the env's documented tables, its real spaces and
observations, and the action count every learner uses."""

import ast
import importlib
import math
import re
from pathlib import Path

import numpy as np
import pytest

import crowdnav_mz
from crowdnav_mz import spaces
from crowdnav_mz.env import ROBOT

env_module = importlib.import_module("crowdnav_mz.env")   # crowdnav_mz.env is also a function

ROW = re.compile(r"^(?:(\d+) \+ (\d+)([a-z]) \+ )?(\d+(?:, \d+)*)\s{2,}([A-Z_]+(?:, [A-Z_]+)*)\s{2,}\S")


def documented_layout(agent: str, doc: str = env_module.__doc__):
    """From the env docstring: the width formula ``(base, stride)`` of ``agent``'s ``Box`` and
    its table's rows as ``(offset, column, name)``, offset ``None`` for the own columns and
    ``(base, stride)`` for the repeated ones."""
    head = re.search(rf"``{agent}``: ``Box\(−inf, inf, \((\d+) \+ (\d+)n,\), float32\)``", doc)
    assert head, f"no Box line for {agent} in the env docstring"
    table = doc[head.end():].split("\n\n")
    table = next(block for block in table if block.lstrip().startswith("====="))
    rows = []
    for line in table.splitlines():
        m = ROW.match(line)
        if m is None:
            continue
        offset = None if m.group(1) is None else (int(m.group(1)), int(m.group(2)))
        columns = [int(c) for c in m.group(4).split(", ")]
        names = m.group(5).split(", ")
        assert len(columns) == len(names), line
        rows += [(offset, c, name) for c, name in zip(columns, names)]
    return (int(head.group(1)), int(head.group(2))), rows


LAYOUTS = {ROBOT: (spaces.ROBOT_DIM, spaces.HUMAN_DIM), "human_k": (spaces.SELF_DIM, spaces.NEIGHBOR_DIM)}


def check_table(agent: str, doc: str = env_module.__doc__) -> None:
    """The table of ``agent`` in ``doc`` names every column once, in order, as spaces does."""
    own, repeated = LAYOUTS[agent]
    (base, stride), rows = documented_layout(agent, doc)
    assert (base, stride) == (own, repeated)
    own_rows = [(c, name) for offset, c, name in rows if offset is None]
    rep_rows = [(offset, c, name) for offset, c, name in rows if offset is not None]
    assert [c for c, _ in own_rows] == list(range(own))
    assert [c for _, c, _ in rep_rows] == list(range(repeated))
    assert {offset for offset, _, _ in rep_rows} == {(base, stride)}
    for c, name in own_rows + [(c, name) for _, c, name in rep_rows]:
        assert getattr(spaces, name) == c, f"{name} is column {getattr(spaces, name)}, the table says {c}"


@pytest.mark.parametrize("agent", list(LAYOUTS))
def test_docstring_tables_name_every_column_as_spaces_does(agent):
    check_table(agent)


@pytest.mark.parametrize("agent,row,wrong", [
    (ROBOT, "5               R_GOAL_DIST", "5               R_V_PREF   "),
    (ROBOT, "2, 3            R_VX, R_VY", "2, 3            R_VY, R_VX"),
    (ROBOT, "9 + 5i + 4      H_RADIUS_SUM", "9 + 5i + 3      H_RADIUS_SUM"),
    ("human_k", "8 + 7k + 5      N_IS_ROBOT", "8 + 7k + 6      N_IS_ROBOT"),
    ("human_k", "``human_k``: ``Box(−inf, inf, (8 + 7n,)", "``human_k``: ``Box(−inf, inf, (8 + 5n,)"),
])
def test_a_wrong_row_fails_the_check(agent, row, wrong):
    doc = env_module.__doc__
    assert doc.count(row) == 1
    with pytest.raises(AssertionError):
        check_table(agent, doc.replace(row, wrong))


def crowd_scenario(scenario_file, n: int, visible: bool = False):
    body = (f'name = "n{n}"\n[robot]\nvisible = {str(visible).lower()}\n'
            f'[[humans]]\ncount = {n}\nspawn = "circle"\ncircle_radius_m = 6.0\n')
    return crowdnav_mz.parallel_env(scenario_file(body, f"n{n}"))


@pytest.mark.parametrize("n", [1, 2, 7, 12])
def test_real_spaces_have_the_documented_widths(scenario_file, n):
    env = crowd_scenario(scenario_file, n)
    (rb, rs), _ = documented_layout(ROBOT)
    (hb, hs), _ = documented_layout("human_k")
    assert env.observation_space(ROBOT).shape == (rb + rs * n,) == (spaces.robot_obs_dim(n),)
    assert env.observation_space("human_0").shape == (hb + hs * n,) == (spaces.human_obs_dim(n),)
    assert env.crowd_spec().obs_dim == spaces.human_obs_dim(n)
    assert spaces.robot_obs_n_humans(spaces.robot_obs_dim(n)) == n
    assert spaces.human_obs_n_slots(spaces.human_obs_dim(n)) == n
    obs, _ = env.reset(seed=0)
    assert {a: o.shape for a, o in obs.items()} == {a: env.observation_space(a).shape for a in obs}
    with pytest.raises(ValueError, match=r"9 \+ 5n"):
        spaces.robot_obs_n_humans(spaces.robot_obs_dim(n) + 1)
    with pytest.raises(ValueError, match=r"8 \+ 7\*K"):
        spaces.human_obs_n_slots(spaces.human_obs_dim(n) - 1)


def test_named_columns_hold_what_the_table_says(scenario_file):
    env = crowd_scenario(scenario_file, 2, visible=True)
    env.reset(seed=0)
    goals = np.array([[1.0, 2.0], [-3.0, 0.5]])
    obs = env.set_state(robot_position=(0.0, -4.0), robot_velocity=(0.0, 0.5),
                        robot_heading=math.pi / 2 + 0.3, human_positions=[[3.0, -4.0], [0.0, 0.0]],
                        human_velocities=[[0.1, 0.2], [0.0, -1.0]], human_goals=goals)
    r = obs[ROBOT]
    s = spaces
    assert (r[s.R_PX], r[s.R_PY], r[s.R_GOAL_HEADING]) == (0.0, 0.0, 0.0)
    assert r[s.R_VEL].tolist() == pytest.approx([0.5, 0.0], abs=1e-7)   # x axis: to the goal
    assert r[s.R_RADIUS] == pytest.approx(env.robot_radius)
    assert r[s.R_GOAL_DIST] == pytest.approx(8.0)
    assert r[s.R_V_PREF] == pytest.approx(env.robot_v_pref)
    assert r[s.R_HEADING] == pytest.approx(0.3)
    h1 = r[s.ROBOT_DIM + s.HUMAN_DIM:]                      # human 1, 4 m ahead, coming closer
    assert h1[s.H_POS].tolist() == pytest.approx([4.0, 0.0], abs=1e-6)
    assert h1[s.H_VEL].tolist() == pytest.approx([-1.0, 0.0], abs=1e-6)
    assert h1[s.H_RADIUS_SUM] == pytest.approx(env.robot_radius + env.human_radius[1])
    h = obs["human_0"]
    assert h[s.POS].tolist() == [3.0, -4.0] and h[s.VEL].tolist() == pytest.approx([0.1, 0.2])
    assert h[s.GOAL].tolist() == [1.0, 2.0] and h[s.RADIUS] == pytest.approx(env.human_radius[0])
    assert h[s.V_PREF] == pytest.approx(env.human_v_pref[0])
    nearest = h[s.SELF_DIM:s.SELF_DIM + s.NEIGHBOR_DIM]      # the robot, 3 m away
    assert nearest[s.N_POS].tolist() == [-3.0, 0.0] and nearest[s.N_VEL].tolist() == [0.0, 0.5]
    assert (nearest[s.N_IS_ROBOT], nearest[s.N_MASK]) == (1.0, 1.0)
    assert nearest[s.N_RADIUS] == pytest.approx(env.robot_radius)
    other = h[s.SELF_DIM + s.NEIGHBOR_DIM:]
    assert (other[s.N_IS_ROBOT], other[s.N_MASK]) == (0.0, 1.0)
    own, slots = s.split_human_obs(env.human_obs_array)
    assert own.shape == (2, s.SELF_DIM) and slots.shape == (2, 2, s.NEIGHBOR_DIM)


def test_action_tables():
    assert spaces.N_ACTIONS == 1 + spaces.N_ROTATIONS * spaces.N_SPEEDS == 81
    assert spaces.STOP_ACTION == 0
    for table in (spaces.unicycle_actions, spaces.holonomic_actions):
        angle, speed = table(1.3)
        assert angle.shape == speed.shape == (spaces.N_ACTIONS,)
        assert angle[spaces.STOP_ACTION] == 0.0 and speed[spaces.STOP_ACTION] == 0.0
        assert np.all(speed[1:] > 0) and speed.max() == pytest.approx(1.3)
    angle, speed = spaces.unicycle_actions(1.0)
    j = np.arange(spaces.N_SPEEDS)
    assert speed[1:1 + spaces.N_SPEEDS].tolist() == pytest.approx(((j + 1) / spaces.N_SPEEDS).tolist())
    assert angle[1::spaces.N_SPEEDS].tolist() == pytest.approx(
        np.linspace(-math.pi, math.pi, spaces.N_ROTATIONS, endpoint=False).tolist())
    angle, speed = spaces.holonomic_actions(1.0)
    assert speed[1:1 + spaces.N_SPEEDS].tolist() == pytest.approx(
        ((np.exp((j + 1) / spaces.N_SPEEDS) - 1) / (math.e - 1)).tolist())
    assert angle[1::spaces.N_SPEEDS].tolist() == pytest.approx(
        np.linspace(0, 2 * math.pi, spaces.N_ROTATIONS, endpoint=False).tolist())
    # The docstring's action description states the same counts.
    doc = env_module.__doc__
    assert doc.count(f"``Discrete({spaces.N_ACTIONS})``") == 2
    assert f"``1 + {spaces.N_SPEEDS}·i + j``" in doc
    assert f"linspace(−π, π, {spaces.N_ROTATIONS}, endpoint=False)" in doc
    assert f"(j + 1)/{spaces.N_SPEEDS} · v_pref" in doc
    assert f"``[0, {spaces.N_ACTIONS})``" in doc


@pytest.mark.parametrize("kinematics", ["unicycle", "holonomic"])
def test_env_networks_and_planner_use_one_action_count(kinematics):
    import torch

    from crowdnav_mz.agents import d3qn, networks, planning

    env = crowdnav_mz.parallel_env("simple", robot__kinematics=kinematics)
    assert env.action_space(ROBOT).n == spaces.N_ACTIONS
    assert env_module.N_ACTIONS is spaces.N_ACTIONS and networks.N_ACTIONS is spaces.N_ACTIONS
    assert d3qn.N_ACTIONS is spaces.N_ACTIONS
    obs, _ = env.reset(seed=0)
    q = networks.QNetwork(networks.ModelConfig())(torch.as_tensor(obs[ROBOT][None]))
    assert q.shape == (1, spaces.N_ACTIONS)
    la = planning.Lookahead()
    assert la.rotation.shape == la.speed_fraction.shape == (spaces.N_ACTIONS,)
    with pytest.raises(ValueError, match="must be an integer in"):
        env.step({ROBOT: spaces.N_ACTIONS, **{a: np.zeros(2) for a in env.human_agents}})


def _stated_time_step_defaults(path: Path) -> list[str]:
    """Where ``path`` states a number as the default of a ``time_step_s``: a parameter's default,
    a dataclass field or a ``.get("time_step_s", number)``."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            args = node.args.posonlyargs + node.args.args
            pairs = list(zip(args[len(args) - len(node.args.defaults):], node.args.defaults))
            pairs += list(zip(node.args.kwonlyargs, node.args.kw_defaults))
            found += [f"{path.name}:{node.lineno}" for a, d in pairs
                      if a.arg == "time_step_s" and isinstance(d, ast.Constant) and d.value is not None]
        elif (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
              and node.target.id == "time_step_s" and isinstance(node.value, ast.Constant)):
            found.append(f"{path.name}:{node.lineno}")
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
              and node.func.attr == "get" and len(node.args) == 2
              and isinstance(node.args[0], ast.Constant) and node.args[0].value == "time_step_s"
              and isinstance(node.args[1], ast.Constant)):
            found.append(f"{path.name}:{node.lineno}")
    return found


def test_one_stated_default_time_step():
    """The default time step is stated once (spaces); every other default refers to it."""
    from crowdnav_mz.agents import networks, planning
    from crowdnav_mz.scenario import Scenario
    from crowdnav_mz.world import World

    assert Scenario(name="x").time_step_s == spaces.DEFAULT_TIME_STEP_S
    assert World(np.array([0.3])).time_step_s == spaces.DEFAULT_TIME_STEP_S
    assert planning.Lookahead().dt == spaces.DEFAULT_TIME_STEP_S
    assert networks.StatePredictor().time_step_s == spaces.DEFAULT_TIME_STEP_S
    root = Path(crowdnav_mz.__file__).resolve().parent
    owned = [root / "world.py", root / "scenario.py", root / "env.py", root / "human_env.py",
             root / "wrappers.py", root.parent / "agents" / "networks.py",
             root.parent / "agents" / "planning.py", root.parent / "agents" / "orca_robot.py",
             *sorted((root.parent / "policies").glob("*.py"))]
    assert [where for path in owned for where in _stated_time_step_defaults(path)] == []
    assert _stated_time_step_defaults(Path(spaces.__file__)) == []    # a constant, not a default
    probe = Path(__file__).with_name("_probe_time_step.py")
    try:
        probe.write_text('def f(time_step_s: float = 0.25): ...\nx = d.get("time_step_s", 0.25)\n')
        assert len(_stated_time_step_defaults(probe)) == 2
    finally:
        probe.unlink()


def test_the_contract_imports_nothing_of_the_project():
    tree = ast.parse(Path(spaces.__file__).read_text())
    imported = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    imported |= {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert not any(m.startswith("crowdnav_mz") for m in imported if m)
    assert crowdnav_mz.policies.CrowdSpec is spaces.CrowdSpec
    from crowdnav_mz.policies import base

    assert base.CrowdSpec is spaces.CrowdSpec and base.SELF_DIM is spaces.SELF_DIM
