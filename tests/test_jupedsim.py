"""JuPedSim's models as crowds (``crowdnav_mz.policies.jupedsim_crowd``): goals, walls, the visible
robot, JuPedSim's own simulation, batches of worlds, and bad parameters.

Skipped when the optional JuPedSim is not installed (the lean install, without its viewer's
PySide6 and VTK: ``pip install "shapely~=2.0" "deprecated~=1.2.18" && pip install --no-deps
jupedsim==1.4.2``); ``tests/test_jupedsim_missing.py`` checks the error without it.
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest

jps = pytest.importorskip("jupedsim")

import crowdnav_mz  # noqa: E402
from crowdnav_mz import fundamental, policies  # noqa: E402
from crowdnav_mz.batched import BatchedCrowdEnv  # noqa: E402
from crowdnav_mz.human_env import HumanCrowdEnv, evaluate_crowd  # noqa: E402
from crowdnav_mz.policies.jupedsim_crowd import (JuPedSimAnticipationModel,  # noqa: E402
                                                 JuPedSimSocialForce, JuPedSimSpeedModel,
                                                 JuPedSimSpeedModelWeidmann)
from crowdnav_mz.spaces import CrowdSpec, human_obs_dim  # noqa: E402

MODELS = [JuPedSimSpeedModel, JuPedSimSocialForce, JuPedSimAnticipationModel]
AVM = JuPedSimAnticipationModel
SPEC = "crowdnav_mz.policies.jupedsim_crowd:"

# A closed 10 m x 10 m room of four wall segments, four circle crossers inside, goals kept.
ROOM = """
name = "room"
time_step_s = 0.25
time_limit_s = 30.0
[robot]
start = [0.0, -4.0]
goal = [0.0, 4.0]
[[humans]]
count = 4
spawn = "circle"
circle_radius_m = 3.0
noise_m = 0.2
[crowd]
non_stop = false
[[obstacles]]
vertices = [[-5.0, -5.0], [5.0, -5.0]]
[[obstacles]]
vertices = [[5.0, -5.0], [5.0, 5.0]]
[[obstacles]]
vertices = [[5.0, 5.0], [-5.0, 5.0]]
[[obstacles]]
vertices = [[-5.0, 5.0], [-5.0, -5.0]]
"""

# One human and the robot: the human walks from (0, -3) to (0, 3) past the standing robot.
ONE_HUMAN = """
name = "one_human_and_robot"
time_step_s = 0.25
time_limit_s = 30.0
[robot]
start = [0.05, -0.5]
goal = [0.05, 4.0]
[[humans]]
count = 1
spawn = "circle"
circle_radius_m = 3.0
[crowd]
non_stop = false
"""


def observe(pos, vel, goal, radius=0.3, v_pref=1.0, slots=None):
    """Human observation rows (float64) of one world, as the env lays them out: own state, then
    every other human, nearest first, then padding."""
    pos, vel, goal = (np.asarray(a, dtype=np.float64) for a in (pos, vel, goal))
    n = len(pos)
    slots = n if slots is None else slots
    radius = np.broadcast_to(radius, n)
    v_pref = np.broadcast_to(v_pref, n)
    out = np.zeros((n, human_obs_dim(slots)))
    for i in range(n):
        out[i, :8] = [*pos[i], *vel[i], radius[i], *goal[i], v_pref[i]]
        others = sorted((j for j in range(n) if j != i), key=lambda j: np.hypot(*(pos[j] - pos[i])))
        for k, j in enumerate(others):
            out[i, 8 + 7 * k:15 + 7 * k] = [*(pos[j] - pos[i]), *vel[j], radius[j], 0.0, 1.0]
    return out


def bound(cls, n, obstacles=(), visible=False, **kw):
    model = cls(**kw)
    model.bind(CrowdSpec(time_step_s=0.25, n_humans=n, n_neighbor_slots=n, robot_visible=visible,
                         obstacles=tuple(obstacles)))
    return model


def step_env(env, model, obs, robot_action=0):
    o = np.stack([obs[a] for a in env.human_agents])
    v = model.act(o)
    actions = {a: v[i] for i, a in enumerate(env.human_agents)}
    if "robot_0" in env.agents:
        actions["robot_0"] = robot_action
    return env.step(actions), v


# ------------------------------------------------------------------------ goals and walls
@pytest.mark.parametrize("cls", MODELS)
def test_humans_reach_their_goals_in_a_closed_room_without_touching_its_walls(cls, scenario_file):
    path = scenario_file(ROOM, "room")
    model = cls()
    r = evaluate_crowd(model, path, episodes=4)
    assert r["crowd"] == cls.name
    assert r["goal_rate"] == 1.0, r
    assert r["wall_hit_rate"] == 0.0 and r["human_collision_rate"] == 0.0, r
    assert 5.0 < r["time_to_goal_s"] < 15.0, r                      # a 6 m walk at 1 m/s
    # the four walls close the room: JuPedSim gets its inside and the floor around it
    assert model.walkable_area.geom_type == "MultiPolygon"
    assert len(model.walkable_area.geoms) == 2


@pytest.mark.parametrize("name", ["corridor", "doorway"])
@pytest.mark.parametrize("cls", MODELS)
def test_no_human_ends_a_step_inside_a_wall(cls, name):
    """The ParallelEnv with the robot standing (doorway: non-stop humans, new goals every few
    steps), and the crowd's env over 10 episodes."""
    env = crowdnav_mz.parallel_env(name, episode_end="time_limit")
    model = cls()
    model.bind(env.crowd_spec())
    worst, moved = np.inf, 0.0
    for seed in range(2):
        obs, _ = env.reset(seed=seed)
        start = env.world.position[1:].copy()
        for _ in range(100):
            (obs, _, _, trunc, _), _ = step_env(env, model, obs)
            worst = min(worst, env.world.obstacle_gaps(slice(1, None)).min())
            if not env.agents:
                break
        moved = max(moved, np.hypot(*(env.world.position[1:] - start).T).max())
    assert moved > 3.0                                   # they did walk, past the walls
    if cls is AVM and name == "doorway":
        # JuPedSim 1.4.2's anticipation model turns a human only away from the nearest wall
        # segment, and at the door posts' convex corners it cuts them, as its own simulation does
        # (test_the_anticipation_models_doorway_is_jupedsims_own): bodies overlap the posts
        # (measured: up to 0.24 m), the centres stay out of them.
        assert worst > -0.3, worst
        return
    assert worst >= 0.0, worst
    r = evaluate_crowd(cls(), name, episodes=10)
    assert r["wall_hit_rate"] == 0.0, r
    # Most get there; the rest deadlock in counterflow at the 1.4 m door or in the corridor, as
    # these models do (measured: speed model 0.82 doorway, 0.90 corridor; social force 0.74,
    # 0.90; anticipation model 0.93 corridor).
    assert r["goal_rate"] >= 0.7, r


def _jupedsim_goal_rate(model, scenario, episodes):
    """The crowd env's first test episodes as JuPedSim's own simulations: every human added at
    its start (at rest), walking to its goal along JuPedSim's route, and standing there (desired
    speed 0) once within its radius of it, as a human that leaves the crowd's env does."""
    env = HumanCrowdEnv(scenario, split="test")
    model.bind(env.crowd_spec())
    steps = round(env.scenario.time_limit_s / env.scenario.time_step_s)
    reached = total = 0
    for seed in range(episodes):
        env.reset(seed=seed)
        o = env.human_obs_array.astype(np.float64)
        sim = jps.Simulation(model=model._jupedsim_model(), geometry=model.walkable_area, dt=0.01)
        ids = []
        for row in o:
            wp = sim.add_waypoint_stage((row[5], row[6]), 0.1)
            params = model._agent_parameters(sim.add_journey(jps.JourneyDescription([wp])), wp)
            model._set_agent(params, (row[0], row[1]), row[4], row[7], (0.0, 0.0))
            ids.append(sim.add_agent(params))
        arrived = np.zeros(len(ids), dtype=bool)
        for _ in range(steps):
            sim.iterate(25)
            for k, i in enumerate(ids):
                gap = np.hypot(*(np.array(sim.agent(i).position) - o[k, 5:7]))
                if not arrived[k] and gap < o[k, 4]:
                    arrived[k] = True
                    sim.agent(i).model.desired_speed = 0.0
        reached += int(arrived.sum())
        total += len(ids)
    return reached / total


def test_the_anticipation_models_doorway_is_jupedsims_own():
    """In counterflow through the 1.4 m door JuPedSim 1.4.2's anticipation model jams: few humans
    get through. The adapter's crowd does what JuPedSim's own simulation of the same episodes
    does (measured: 0.08 of the goals reached, both)."""
    ours = evaluate_crowd(AVM(), "doorway", episodes=10)["goal_rate"]
    own = _jupedsim_goal_rate(AVM(), "doorway", 10)
    assert abs(ours - own) <= 0.1, (ours, own)


@pytest.mark.parametrize("cls", MODELS)
def test_a_wall_between_a_human_and_its_goal_is_walked_round_on_jupedsims_route(cls):
    """Goal straight behind a 6 m wall: JuPedSim's routing (a waypoint stage) takes the human
    round its end (straight at it, the human would stand at the wall)."""
    model = bound(cls, 1, [((-3.0, 0.0), (3.0, 0.0))])
    p, v, goal = np.array([[0.3, -2.0]]), np.zeros((1, 2)), np.array([[0.3, 2.0]])
    gaps = []
    for _ in range(60):
        v = model.act(observe(p, v, goal))
        p = p + v * 0.25
        gaps.append(abs(p[0, 1]) if abs(p[0, 0]) <= 3.0 else np.hypot(abs(p[0, 0]) - 3.0, p[0, 1]))
    assert np.hypot(*(p[0] - goal[0])) < 0.3
    # the anticipation model cuts the wall's end as it does the door posts' (measured: the centre
    # 0.17 m from the wall, the body over it by 0.13 m)
    assert min(gaps) > (0.15 if cls is AVM else 0.3)


# ------------------------------------------------------------------------ the robot
def _run_past_robot(cls, visible, scenario_file, steps=32):
    path = scenario_file(ONE_HUMAN, "one_human")
    env = crowdnav_mz.parallel_env(path, robot__visible=visible, episode_end="time_limit")
    model = cls()
    model.bind(env.crowd_spec())
    env.reset(seed=0)
    robot = np.array([0.05, -0.5])
    obs = env.set_state(robot_position=robot, robot_velocity=(0.0, 0.0),
                        human_positions=[[0.0, -3.0]], human_goals=[[0.0, 3.0]],
                        human_velocities=[[0.0, 0.0]])
    track = [env.world.position[1].copy()]
    for _ in range(steps):
        (obs, _, _, _, _), _ = step_env(env, model, obs)
        track.append(env.world.position[1].copy())
    np.testing.assert_allclose(env.world.position[0], robot)          # it stood still
    return np.array(track), robot


@pytest.mark.parametrize("cls", MODELS)
def test_a_visible_robot_in_the_path_is_avoided_and_an_invisible_one_is_not_seen(cls, scenario_file):
    seen, robot = _run_past_robot(cls, True, scenario_file)
    blind, _ = _run_past_robot(cls, False, scenario_file)
    gap_seen = np.hypot(*(seen - robot).T).min()
    gap_blind = np.hypot(*(blind - robot).T).min()
    # Unseen, the robot is not there for JuPedSim: the human walks the straight line through it.
    assert np.abs(blind[:, 0]).max() == 0.0
    assert gap_blind < 0.1
    # Seen, it is a standing JuPedSim agent: the path bends round it, never overlapping it
    # (radii 0.3 + 0.3), and the human still gets past it (measured: speed model 0.81 m closest
    # centre distance, bending 0.87 m aside; social force 0.68 m, 0.91 m; anticipation model
    # 1.04 m, 0.99 m).
    assert gap_seen >= 0.6, gap_seen
    assert np.abs(seen[:, 0]).max() > 0.3
    assert seen[-1, 1] > 0.5


# ------------------------------------------------------------------------ JuPedSim's own run
def _persistent(model, pos, goal, steps):
    """The same scene as one JuPedSim simulation kept across the steps."""
    sim = jps.Simulation(model=model._jupedsim_model(), geometry=model.walkable_area, dt=0.01)
    stage = sim.add_direct_steering_stage()
    journey = sim.add_journey(jps.JourneyDescription([stage]))
    ids = []
    for p, g in zip(pos, goal):
        params = model._agent_parameters(journey, stage)
        model._set_agent(params, tuple(map(float, p)), 0.3, 1.0, (0.0, 0.0))
        ids.append(sim.add_agent(params))
        sim.agent(ids[-1]).target = tuple(map(float, g))
    out = []
    for _ in range(steps):
        sim.iterate(25)
        out.append([sim.agent(i).position for i in ids])
    return np.array(out)


def _rebuilt(model, pos, goal, steps, forget=False, dtype=np.float64):
    p, v = np.array(pos, dtype=np.float64), np.zeros((len(pos), 2))
    out = []
    for _ in range(steps):
        if forget:
            model._carried.clear()
        v = model.act(observe(p, v, goal).astype(dtype))
        p = p + v * 0.25
        out.append(p.copy())
    return np.array(out)


# Speed model: two humans passing each other, starting 0.6 m apart sideways, and one along a
# wall, a box nearby.
PASS = (np.array([[-4.0, 0.3], [4.0, -0.3], [-4.0, 2.0]]),
        np.array([[4.0, 0.3], [-4.0, -0.3], [4.0, 2.0]]),
        [((-6.0, 2.6), (6.0, 2.6)), ((-1.0, -3.0), (1.0, -3.0), (1.0, -2.0), (-1.0, -2.0))])
_CROSS = np.array([[-4.0, 0.3], [4.0, -0.3], [0.4, -4.0], [-0.4, 4.0]])
CROSS = (_CROSS, -_CROSS, [])           # social force: four humans crossing at the centre
# Anticipation model: the two passing each other, and one walking the other way along a longer
# wall, each goal more than JuPedSim's 3 m neighbourhood from the others' (standing at its goal, a
# human's perception of the others flips with the last bit of rounding: module docstring)
AVM_PASS = (np.array([[-4.0, 0.3], [4.0, -0.3], [1.0, 2.0]]),
            np.array([[4.0, 0.3], [-4.0, -0.3], [-8.0, 2.0]]),
            [((-9.0, 2.6), (9.0, 2.6)), PASS[2][1]])


@pytest.mark.parametrize("cls,scene", [(JuPedSimSpeedModel, PASS), (JuPedSimSocialForce, CROSS),
                                       (AVM, AVM_PASS)])
def test_a_run_rebuilt_every_step_is_jupedsims_own_simulation(cls, scene):
    """Observations in float64 (no float32 rounding) and no speed limit reached: 20 s rebuilt
    from the observations step by step equal JuPedSim's one simulation of the scene."""
    pos, goal, obstacles = scene
    model = bound(cls, len(pos), obstacles)
    ref = _persistent(model, pos, goal, 80)
    got = _rebuilt(model, pos, goal, 80)
    assert np.abs(got - ref).max() < 1e-9
    # the env's float32 observations: for the first 15 s their rounding stays that small here
    # (measured: 1e-7 m speed model, 6e-6 m social force, 8e-7 m anticipation model; it grows
    # at the goals, 3 mm by 20 s)
    f32 = _rebuilt(bound(cls, len(pos), obstacles), pos, goal, 60, dtype=np.float32)
    assert np.abs(f32 - ref[:60]).max() < 1e-4
    assert np.abs(got[-1] - goal).max() < 0.3                        # they got there
    closest = min(np.hypot(*(ref[:, i] - ref[:, j]).T).min()
                  for i in range(len(pos)) for j in range(i))
    # and met on the way (the anticipation model steps aside early: measured 1.49 m)
    assert closest < (1.6 if cls is AVM else 0.9)
    if cls is JuPedSimSocialForce:
        # the carried velocity is what makes it JuPedSim's: restarting every step from the
        # observed (mean) velocity lags far behind (measured: 1.8 m)
        lagging = _rebuilt(bound(cls, len(pos)), pos, goal, 80, forget=True)
        assert np.abs(lagging - ref).max() > 0.5
    if cls is AVM:
        # JuPedSim's generator broke no tie here (another seed gives the same run), and the
        # carried orientation and velocity make it JuPedSim's: started every step from the
        # observed (mean) velocity the humans part from it (measured: 0.09 m)
        other = _persistent(bound(cls, len(pos), obstacles, rng_seed=7), pos, goal, 80)
        np.testing.assert_array_equal(other, ref)
        lagging = _rebuilt(bound(cls, len(pos), obstacles), pos, goal, 80, forget=True)
        assert np.abs(lagging - ref).max() > 0.05


def test_the_anticipation_models_orientation_is_carried_through_a_crossing():
    """Four humans crossing at the centre (the social force's scene; they jam there, JuPedSim's
    own run as well): rebuilt every step they are JuPedSim's one simulation; restarted every
    step from the observed velocity they are not (measured: 4e-13 m, and 4.4 m)."""
    pos, goal, obstacles = CROSS
    model = bound(AVM, len(pos), obstacles)
    ref = _persistent(model, pos, goal, 80)
    assert np.abs(_rebuilt(model, pos, goal, 80) - ref).max() < 1e-9
    lagging = _rebuilt(bound(AVM, len(pos)), pos, goal, 80, forget=True)
    assert np.abs(lagging - ref).max() > 1.0


@pytest.mark.parametrize("cls", MODELS)
def test_one_step_is_a_fresh_jupedsim_simulation_and_the_env_lands_humans_there(cls):
    """A doorway scene with a visible robot: ``act`` moves the humans exactly as a new JuPedSim
    simulation of the observed scene does (the robot a standing agent; the social-force model's
    velocities limited to ``V_PREF`` after every iteration), and the env's ``p += v·dt`` puts
    them there. The anticipation model's state (orientation and velocity) cannot be given to a
    new JuPedSim agent, so for it this is the first step (humans at rest: JuPedSim's new agents);
    its later steps are test_a_run_rebuilt_every_step_is_jupedsims_own_simulation's."""
    env = crowdnav_mz.parallel_env("doorway", robot__visible=True, split="test")
    model = cls()
    model.bind(env.crowd_spec())
    obs, _ = env.reset(seed=4)
    for _ in range(0 if cls is AVM else 6):
        (obs, *_), _ = step_env(env, model, obs)
    o = np.stack([obs[a] for a in env.human_agents]).astype(np.float64)
    v = model.act(o)
    sim = jps.Simulation(model=model._jupedsim_model(), geometry=model.walkable_area, dt=0.01)
    stage = sim.add_direct_steering_stage()
    journey = sim.add_journey(jps.JourneyDescription([stage]))
    ids = []
    carried = model._carried[-2] if cls is JuPedSimSocialForce else None   # the call before
    for row in o:
        vel = (0.0, 0.0)
        if carried is not None:             # the end velocity JuPedSim gave this human, if found
            gap = np.abs(carried[0] - row[[0, 1, 2, 3]]).max(1)
            vel = tuple(carried[1][gap.argmin()]) if gap.min() < 1e-4 else (row[2], row[3])
        wp = sim.add_waypoint_stage((row[5], row[6]), 0.1)    # JuPedSim routes to each goal
        params = model._agent_parameters(sim.add_journey(jps.JourneyDescription([wp])), wp)
        model._set_agent(params, (row[0], row[1]), row[4], row[7], vel)
        ids.append(sim.add_agent(params))
    r = env.world.position[0]
    params = model._agent_parameters(journey, stage)
    model._set_agent(params, (float(r[0]), float(r[1])), float(env.world.radius[0]), 0.0,
                     tuple(map(float, env.world.velocity[0])))
    sim.agent(sim.add_agent(params)).target = (float(r[0]), float(r[1]))
    if cls is JuPedSimSocialForce:         # the speed limit, applied after every iteration
        for _ in range(25):
            sim.iterate(1)
            for i, row in zip(ids, o):
                state = sim.agent(i).model
                vx, vy = state.velocity
                s = np.hypot(vx, vy)
                if s > row[7]:
                    state.velocity = (vx * row[7] / s, vy * row[7] / s)
    else:
        sim.iterate(25)
    after = np.array([sim.agent(i).position for i in ids])
    expected = (after - o[:, :2]) / 0.25
    capped = np.hypot(*expected.T) > o[:, 7]
    assert (~capped).sum() >= 3
    np.testing.assert_allclose(v[~capped], expected[~capped], rtol=0, atol=1e-9)
    actions = {a: v[i] for i, a in enumerate(env.human_agents)}
    actions["robot_0"] = 0
    env.step(actions)
    land = env.world.position[1:][~capped]
    np.testing.assert_allclose(land, after[~capped], rtol=0, atol=1e-6)


# ------------------------------------------------------------------------ rows and worlds
@pytest.mark.parametrize("cls", MODELS)
def test_stacked_worlds_equal_one_world_at_a_time(cls):
    """The batched world: three doorway worlds with a visible robot stacked world-major, one
    model for all, against three ParallelEnvs each with its own model — the same velocities and
    the same episodes, step for step."""
    seeds = [10, 11, 12]
    K = len(seeds)
    batched = BatchedCrowdEnv("doorway", K, split="test", autoreset=False, robot__visible=True,
                              episode_end="time_limit")
    shared = cls()
    shared.bind(batched.crowd_spec())
    batched.reset(seeds)
    envs = [crowdnav_mz.parallel_env("doorway", split="test", robot__visible=True,
                                     episode_end="time_limit") for _ in seeds]
    alone = [cls() for _ in seeds]
    obs = []
    for env, m, s in zip(envs, alone, seeds):
        m.bind(env.crowd_spec())
        obs.append(env.reset(seed=s)[0])
    n = batched.n_humans
    for _ in range(40):
        stacked = shared.act(batched.human_obs.reshape(K * n, -1)).reshape(K, n, 2)
        for k, (env, m) in enumerate(zip(envs, alone)):
            (obs[k], *_), v = step_env(env, m, obs[k])
            np.testing.assert_array_equal(stacked[k], v)
        batched.step(np.zeros(K, dtype=np.int64), stacked)
        for k, env in enumerate(envs):
            np.testing.assert_array_equal(batched.position[k], env.world.position)


@pytest.mark.parametrize("cls", MODELS)
def test_rows_in_any_order_subsets_and_duplicate_worlds(cls):
    """Three worlds on the same floor (stacked into one simulation they would collide)."""
    rng = np.random.default_rng(3)
    worlds = []
    for k in range(3):
        pos = np.c_[rng.uniform(-1.0, 1.0, 4), np.arange(4) * 1.2 - 1.8]  # each world's own
        worlds.append(observe(pos, rng.uniform(-0.5, 0.5, (4, 2)), -pos[::-1]))
    assert min(np.hypot(*(worlds[0][i, :2] - worlds[1][j, :2])) for i in range(4)
               for j in range(4)) < 0.6                                # they would overlap
    alone = [bound(cls, 4).act(w) for w in worlds]
    stacked = np.vstack(worlds)
    np.testing.assert_array_equal(bound(cls, 4).act(stacked), np.vstack(alone))
    # shuffled rows
    perm = rng.permutation(len(stacked))
    np.testing.assert_array_equal(bound(cls, 4).act(stacked[perm]), np.vstack(alone)[perm])
    # a subset: rows 1 and 3 of world 0 have left; they stay in the others' slots, held still
    keep = [0, 2] + list(range(4, 12))
    sub = bound(cls, 4).act(stacked[keep])
    np.testing.assert_array_equal(sub[2:], np.vstack(alone[1:]))
    np.testing.assert_array_equal(sub[:2], bound(cls, 4).act(worlds[0][[0, 2]]))
    # the same world twice is computed once, with the same result
    np.testing.assert_array_equal(bound(cls, 4).act(np.vstack([worlds[1], worlds[1]])),
                                  np.vstack([alone[1], alone[1]]))
    # all-zero rows (humans that have left a vector env) get velocity 0
    z = np.vstack([worlds[2], np.zeros((2, worlds[2].shape[1]))])
    got = bound(cls, 4).act(z)
    np.testing.assert_array_equal(got[:4], alone[2])
    np.testing.assert_array_equal(got[4:], 0.0)


@pytest.mark.parametrize("cls", MODELS)
def test_rows_that_cannot_be_split_into_worlds_are_refused_by_name(cls):
    pos = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]])
    w = observe(pos, np.zeros((3, 2)), -pos)
    bad = w.copy()
    bad[1, 8:] = 0.0                          # row 1 lists nobody: not the world of rows 0 and 2
    with pytest.raises(ValueError, match="cannot split the observation rows into worlds"):
        bound(cls, 3).act(bad)
    twin = np.vstack([w, w[:1]])
    twin[3, 5] += 1.0                         # a second human on row 0's spot, another goal
    with pytest.raises(ValueError, match="cannot be split into worlds"):
        bound(cls, 3).act(twin)


# ------------------------------------------------------------------------ JuPedSim's rules
@pytest.mark.parametrize("cls", MODELS)
def test_overlapping_humans_and_humans_touching_walls_are_simulated(cls):
    """JuPedSim refuses to add such agents; the model adds them small and gives them their radius
    back, so the overlap is what JuPedSim resolves (speed and social-force models: within the
    first step; the anticipation model: within the second)."""
    pos = np.array([[0.0, 0.0], [0.4, 0.0], [3.0, 0.75]])       # 0 and 1 overlap by 0.2 m,
    goal = np.array([[4.0, 0.0], [-4.0, 0.0], [-3.0, 0.75]])    # 2 overlaps the wall by 0.05 m
    if cls is AVM:
        # Exactly head-on, JuPedSim 1.4.2's anticipation model holds the pair still: its speed is
        # the spacing ahead over the time gap, none for an overlap, and turning aside keeps the
        # other within its path (JuPedSim's later releases give it a creep speed). 5 cm aside,
        # they part.
        pos[1, 1] = 0.05
    model = bound(cls, 3, [((-5.0, 1.0), (5.0, 1.0))])
    p, v = pos.copy(), np.zeros((3, 2))
    for t in range(12):
        v = model.act(observe(p, v, goal))
        p = p + v * 0.25
        assert 1.0 - p[2, 1] > 0.3, (t, p[2])                          # off the wall
        if t == (1 if cls is AVM else 0):
            assert np.hypot(*(p[0] - p[1])) > 0.6                       # apart


@pytest.mark.parametrize("cls", MODELS)
def test_humans_or_goals_outside_the_walkable_area_are_named(cls):
    model = bound(cls, 1, [((1.0, -1.0), (2.0, -1.0), (2.0, 1.0), (1.0, 1.0))], area_margin_m=10.0)
    with pytest.raises(ValueError, match=r"human row 0 at \(30\.0000, 0\.0000\) is outside .*"
                                         r"larger area_margin_m"):
        model.act(observe([[30.0, 0.0]], [[0.0, 0.0]], [[0.0, 0.0]], slots=1))
    with pytest.raises(ValueError, match=r"human row 0 at \(1\.5000, 0\.0000\) is inside an obstacle"):
        model.act(observe([[1.5, 0.0]], [[0.0, 0.0]], [[0.0, 0.0]], slots=1))
    with pytest.raises(ValueError, match="the goal of human row 0 .* is inside an obstacle"):
        model.act(observe([[-2.0, 0.0]], [[0.0, 0.0]], [[1.5, 0.0]], slots=1))


# ------------------------------------------------------------------------ parameters
def test_parameters_default_to_jupedsims_and_are_registered_by_module_path():
    cfsm = policies.make(SPEC + "JuPedSimSpeedModel", time_gap=1.5)
    assert cfsm.name == "jupedsim_cfsm" and cfsm.params()["time_gap"] == 1.5
    d = jps.CollisionFreeSpeedModel()
    a = jps.CollisionFreeSpeedModelAgentParameters()
    defaults = JuPedSimSpeedModel().params()
    assert (defaults["strength_neighbor_repulsion"], defaults["range_neighbor_repulsion"],
            defaults["strength_geometry_repulsion"], defaults["range_geometry_repulsion"],
            defaults["time_gap"]) == (d.strength_neighbor_repulsion, d.range_neighbor_repulsion,
                                      d.strength_geometry_repulsion, d.range_geometry_repulsion,
                                      a.time_gap)
    sfm = policies.make(SPEC + "JuPedSimSocialForce")
    assert sfm.name == "jupedsim_sfm"
    d, a = jps.SocialForceModel(), jps.SocialForceModelAgentParameters()
    p = sfm.params()
    assert (p["body_force"], p["friction"]) == (d.body_force, d.friction)
    assert ((p["mass"], p["reaction_time"], p["agent_scale"], p["obstacle_scale"],
             p["force_distance"]) == (a.mass, a.reaction_time, a.agent_scale, a.obstacle_scale,
                                      a.force_distance))
    assert p["dt_s"] == 0.01 and p["area_margin_m"] == 100.0 and p["wall_thickness_m"] == 0.02
    avm = policies.make("jupedsim_avm")
    assert type(avm) is JuPedSimAnticipationModel and avm.name == "jupedsim_avm"
    assert policies.make(SPEC + "JuPedSimAnticipationModel", anticipation_time=2.0).params()[
        "anticipation_time"] == 2.0
    d, a = jps.AnticipationVelocityModel(), jps.AnticipationVelocityModelAgentParameters()
    p = avm.params()
    assert p["pushout_strength"] == d.pushout_strength
    assert ((p["time_gap"], p["strength_neighbor_repulsion"], p["range_neighbor_repulsion"],
             p["wall_buffer_distance"], p["anticipation_time"], p["reaction_time"])
            == (a.time_gap, a.strength_neighbor_repulsion, a.range_neighbor_repulsion,
                a.wall_buffer_distance, a.anticipation_time, a.reaction_time))
    # JuPedSim draws its generator's seed at random; here it is fixed, so that runs repeat
    assert p["rng_seed"] == 0 and AVM(rng_seed=2**64 - 1).rng_seed == 2**64 - 1
    assert p["dt_s"] == 0.01 and p["area_margin_m"] == 100.0 and p["wall_thickness_m"] == 0.02
    # a copy for worker processes rebuilds its simulations
    env = crowdnav_mz.parallel_env("corridor")
    obs, _ = env.reset(seed=1)
    o = np.stack([obs[a] for a in env.human_agents])
    for model in (sfm, avm):
        model.bind(env.crowd_spec())
        np.testing.assert_array_equal(pickle.loads(pickle.dumps(model)).act(o), model.act(o))


@pytest.mark.parametrize("cls,kwargs,message", [
    (JuPedSimSpeedModel, {"time_gap": 0.0}, "time_gap must be > 0"),
    (JuPedSimSpeedModel, {"time_gap": 20.0}, r"time_gap must lie in \[0.1, 10\]"),
    (JuPedSimSpeedModel, {"range_neighbor_repulsion": "far"}, "range_neighbor_repulsion must be a real"),
    (JuPedSimSpeedModel, {"strength_geometry_repulsion": -1.0}, "strength_geometry_repulsion must be >= 0"),
    (JuPedSimSpeedModel, {"range_geometry_repulsion": float("nan")}, "range_geometry_repulsion must not be NaN"),
    (JuPedSimSocialForce, {"mass": 0.0}, "mass must be > 0"),
    (JuPedSimSocialForce, {"reaction_time": -0.5}, "reaction_time must be > 0"),
    (JuPedSimSocialForce, {"force_distance": True}, "force_distance must be a real"),
    (JuPedSimSocialForce, {"body_force": float("inf")}, "body_force must be finite"),
    (JuPedSimSocialForce, {"dt_s": 0.0}, "dt_s must be > 0"),
    (JuPedSimSocialForce, {"wall_thickness_m": 0.0}, "wall_thickness_m must be > 0"),
    (JuPedSimSpeedModel, {"area_margin_m": -5.0}, "area_margin_m must be > 0"),
    (JuPedSimSpeedModel, {"obstacles": [[(0.0, 0.0)]]}, "obstacles\\[0\\] must be a list of at least two"),
    (AVM, {"time_gap": 0.0}, "time_gap must be > 0"),
    (AVM, {"time_gap": 10.5}, r"time_gap must lie in \(0, 10\] s \(JuPedSim's range\)"),
    (AVM, {"strength_neighbor_repulsion": -1.0}, "strength_neighbor_repulsion must be >= 0"),
    (AVM, {"strength_neighbor_repulsion": 25.0}, r"strength_neighbor_repulsion must lie in \[0, 20\]"),
    (AVM, {"range_neighbor_repulsion": 0.0}, "range_neighbor_repulsion must be > 0"),
    (AVM, {"range_neighbor_repulsion": 6.0}, r"range_neighbor_repulsion must lie in \(0, 5\] m"),
    (AVM, {"wall_buffer_distance": 1.5}, r"wall_buffer_distance must lie in \[0, 1\] m"),
    (AVM, {"wall_buffer_distance": "near"}, "wall_buffer_distance must be a real"),
    (AVM, {"anticipation_time": float("nan")}, "anticipation_time must not be NaN"),
    (AVM, {"anticipation_time": 6.0}, r"anticipation_time must lie in \[0, 5\] s"),
    (AVM, {"reaction_time": 0.0}, "reaction_time must be > 0"),
    (AVM, {"reaction_time": 1.5}, r"reaction_time must lie in \(0, 1\] s"),
    (AVM, {"pushout_strength": -0.3}, "pushout_strength must be >= 0"),
    (AVM, {"pushout_strength": float("inf")}, "pushout_strength must be finite"),
    (AVM, {"rng_seed": 1.5}, "rng_seed must be an integer"),
    (AVM, {"rng_seed": True}, "rng_seed must be an integer"),
    (AVM, {"rng_seed": -1}, r"rng_seed must lie in \[0, 2\*\*64 - 1\]"),
    (AVM, {"rng_seed": 2**64}, r"rng_seed must lie in \[0, 2\*\*64 - 1\]"),
    (AVM, {"dt_s": -0.01}, "dt_s must be > 0"),
])
def test_bad_parameters_are_named(cls, kwargs, message):
    with pytest.raises(ValueError, match=message):
        cls(**kwargs)


@pytest.mark.parametrize("cls", MODELS)
def test_a_dt_that_does_not_divide_the_time_step_is_refused(cls):
    with pytest.raises(ValueError, match=r"dt_s=0.03 must divide the env's time step of 0.25 s"):
        bound(cls, 2, dt_s=0.03)
    with pytest.raises(ValueError, match=r"dt_s=0.3 must divide"):
        cls(dt_s=0.3, time_step_s=0.25)
    m = bound(cls, 2, dt_s=0.05)                                    # 5 iterations: fine
    assert m.substeps == 5
    with pytest.raises(ValueError, match="needs the time step"):
        cls().act(observe([[0.0, 0.0]], [[0.0, 0.0]], [[1.0, 0.0]], slots=1))
    with pytest.raises(ValueError, match=r"shape \(m, 22\)"):
        bound(cls, 2).act(observe([[0.0, 0.0]], [[0.0, 0.0]], [[1.0, 0.0]], slots=1))
    with pytest.raises(ValueError, match="unexpected keyword"):
        policies.make(SPEC + cls.__name__, tau_s=1.0)


def _dense_one_way_block(length_m, seed):
    """A block of the fundamental-diagram corridor (walls at y = ±1.5): humans of radius 0.2 m on
    a jittered 0.5 m lattice (4 /m²) filling ``[0, length_m]`` across the corridor, preferred
    speeds from N(1.34, 0.26) m/s cut to [0.7, 2.0], all starting at them along +x."""
    rng = np.random.default_rng(seed)
    columns, lanes = round(2 * length_m), 6
    dx, dy = length_m / columns, 3.0 / lanes
    gx, gy = np.meshgrid(dx * (np.arange(columns) + 0.5), -1.5 + dy * (np.arange(lanes) + 0.5),
                         indexing="ij")
    pos = np.column_stack([gx.ravel(), gy.ravel()])
    pos += rng.uniform(-1.0, 1.0, pos.shape) * (0.45 * (dx - 0.4), 0.45 * (dy - 0.4))
    v_pref = np.clip(rng.normal(1.34, 0.26, len(pos)), 0.7, 2.0)
    return pos, v_pref


@pytest.mark.parametrize("length_m,seed,squeeze", [(2.0, 16, 1.0), (3.0, 3, 1.0), (3.0, 0, 0.7)])
@pytest.mark.parametrize("cls", MODELS)
def test_a_dense_crowd_pushed_beyond_its_speed_limit_stays_in_the_corridor(cls, length_m, seed,
                                                                          squeeze):
    """Regression: at 4 /m² the social-force model pushes humans faster than their V_PREF. Limiting
    only the step's result (the env's speed limit) left the pushed humans behind the places their
    neighbours' motion had been computed against: overlaps of 0.1–0.2 m within two or three
    steps, at which JuPedSim's integration at dt = 0.01 s diverges and flings a human out of the
    corridor and beyond the walkable area (JuPedSim's ``RuntimeError: Point (...) is outside of
    accessible area``). The limit now applies inside the simulation, after every iteration; that
    also keeps the integration bounded where the observation itself holds overlaps (the block
    squeezed to 0.7 of its length: up to 9 cm, which diverged in the first step)."""
    pos, v_pref = _dense_one_way_block(length_m, seed)
    pos[:, 0] *= squeeze
    n = len(pos)
    model = bound(cls, n, [((-20.0, 1.5), (30.0, 1.5)), ((-20.0, -1.5), (30.0, -1.5))])
    p, v = pos.copy(), np.column_stack([v_pref, np.zeros(n)])

    def closest_pair(q):
        return (np.hypot(*(q[:, None] - q[None]).transpose(2, 0, 1)) + 9.0 * np.eye(n)).min()

    start, closest = closest_pair(pos), np.inf
    for _ in range(12):
        goal = np.column_stack([p[:, 0] + 8.0, p[:, 1]])        # renewed 8 m ahead, as there
        v = model.act(observe(p, v, goal, radius=0.2, v_pref=v_pref))
        assert (np.hypot(*v.T) <= v_pref * (1 + 1e-12)).all()
        p = p + v * 0.25
        closest = min(closest, closest_pair(p))
        assert np.abs(p[:, 1]).max() < 1.49                     # off the 2 cm wall strips
    # no overlaps deeper than 5 cm or than the start's (radii 0.2 + 0.2; measured: unsqueezed
    # 0.48 m speed model, 0.41 m social force; squeezed from 0.31 m: 0.33 m and 0.37 m)
    assert closest > min(0.35, start - 0.01), (start, closest)
    assert p[:, 0].mean() - pos[:, 0].mean() > 1.0             # the block walked on


def test_the_weidmann_calibration_is_the_speed_model_with_two_defaults_changed():
    model = policies.make("jupedsim_cfsm_weidmann")
    assert isinstance(model, JuPedSimSpeedModel) and model.name == "jupedsim_cfsm_weidmann"
    p, d = model.params(), JuPedSimSpeedModel().params()
    assert (p["time_gap"], p["range_neighbor_repulsion"]) == (0.7, 0.15)
    changed = {"time_gap", "range_neighbor_repulsion"}
    assert {k: v for k, v in p.items() if k not in changed} \
        == {k: v for k, v in d.items() if k not in changed}
    assert policies.make("jupedsim_cfsm_weidmann", time_gap=0.9).params()["time_gap"] == 0.9
    with pytest.raises(ValueError, match=r"time_gap must lie in \[0.1, 10\]"):
        JuPedSimSpeedModelWeidmann(time_gap=20.0)


@pytest.mark.parametrize("density", [0.75, 2.0])
def test_the_calibrated_speed_model_walks_at_weidmanns_speed_where_the_default_is_slow(density):
    # a draw the calibration never saw; pooled over the frames of one run
    layout = fundamental.corridor_flow(density, "one-way", seed=3)
    error = {}
    for name in ("jupedsim_cfsm", "jupedsim_cfsm_weidmann"):
        pts = fundamental.samples(fundamental.run(policies.make(name), layout), layout)
        error[name] = pts[:, 1].mean() - float(fundamental.weidmann_speed(pts[:, 0].mean()))
    assert abs(error["jupedsim_cfsm_weidmann"]) < 0.15            # measured: -0.07 / -0.11
    assert error["jupedsim_cfsm"] < -0.18                          # measured: -0.23 / -0.27
