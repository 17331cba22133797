"""The fundamental-diagram corridor: Weidmann's relation, the corridor family's starting states,
and the density and speed estimators on hand-built trajectories."""

import math

import numpy as np
import pytest

from crowdnav_mz import fundamental as F


def test_weidmann_speed_at_known_densities():
    # v = 1.34 (1 − exp(−1.913 (1/ρ − 1/5.4)))
    assert F.weidmann_speed(1.0) == pytest.approx(1.34 * (1 - math.exp(-1.913 * (1 - 1 / 5.4))))
    assert F.weidmann_speed(1.0) == pytest.approx(1.058, abs=1e-3)
    assert F.weidmann_speed(2.0) == pytest.approx(0.607, abs=1e-3)
    assert F.weidmann_speed(5.4) == 0.0 and F.weidmann_speed(6.0) == 0.0
    assert F.weidmann_speed(0.01) == pytest.approx(1.34, abs=1e-12)
    speeds = F.weidmann_speed(np.linspace(0.2, 5.4, 50))
    assert np.all(np.diff(speeds) < 0)
    with pytest.raises(ValueError, match="densities must be > 0"):
        F.weidmann_speed([1.0, 0.0])


def lattice(n_x, n_y, dx, dy, x0=0.0):
    gx, gy = np.meshgrid(x0 + dx * np.arange(n_x), -1.0 + dy * np.arange(n_y), indexing="ij")
    return np.column_stack([gx.ravel(), gy.ravel()])


def test_density_counts_centres_in_the_area_per_frame():
    # 20 columns 0.5 m apart from x = −5, 4 lanes: 8 columns (x = −2 … 1.5) lie in [−2, 2)
    p = lattice(20, 4, 0.5, 0.5, x0=-5.0)
    frames = np.stack([p, p + (0.25, 0.0), p + (0.5, 0.0)])
    rho = F.area_density(frames, (-2.0, 2.0), 3.0)
    # frame 1: columns at −1.75 … 1.75 (8 columns again); frame 2 the same as frame 0
    np.testing.assert_allclose(rho, [32 / 12, 32 / 12, 32 / 12])
    sparse = np.stack([p[:4], p[:4] + (4.0, 0.0)])       # one column at −5, then at −1
    np.testing.assert_allclose(F.area_density(sparse, (-2.0, 2.0), 3.0), [0.0, 4 / 12])
    with pytest.raises(ValueError, match="x1 > x0"):
        F.area_density(frames, (2.0, -2.0), 3.0)


def test_speed_is_the_mean_along_each_walking_direction_of_those_inside():
    p = np.array([[0.0, 0.0], [1.0, 0.5], [10.0, 0.0]])
    directions = np.array([1.0, -1.0, 1.0])
    # over one 0.25 s step: +0.3 m, −0.2 m (walking −x: +0.8 m/s), and one outside the area
    frames = np.stack([p, p + [[0.3, 0.1], [-0.2, 0.0], [5.0, 0.0]]])
    v = F.area_speed(frames, directions, 0.25, (-2.0, 2.0))
    np.testing.assert_allclose(v, [(1.2 + 0.8) / 2])
    # a human pushed back against its direction counts negative; an empty area is NaN
    back = np.stack([p[:1], p[:1] - (0.1, 0.0)])
    np.testing.assert_allclose(F.area_speed(back, directions[:1], 0.25, (-2.0, 2.0)), [-0.4])
    empty = np.stack([p[2:], p[2:]])
    assert np.isnan(F.area_speed(empty, directions[2:], 0.25, (-2.0, 2.0))[0])


def test_diagram_bins_samples_and_compares_with_weidmann():
    pts = np.array([[0.6, 1.2], [0.8, 1.0], [1.6, 0.7], [4.0, 0.1], [0.2, 1.3]])
    bins = F.diagram(pts)
    assert [(b["bin_lo"], b["bin_hi"], b["samples"]) for b in bins] == [
        (0.5, 1.0, 2), (1.5, 2.0, 1), (3.5, 4.0, 1)]          # 0.2 lies below the first bin
    first = bins[0]
    assert first["density"] == pytest.approx(0.7) and first["speed_mps"] == pytest.approx(1.1)
    assert first["weidmann_mps"] == pytest.approx(float(F.weidmann_speed(0.7)))
    assert first["error_mps"] == pytest.approx(1.1 - float(F.weidmann_speed(0.7)))


@pytest.mark.parametrize("density", [0.5, 2.0, 4.0])
def test_corridor_flow_fills_the_band_at_the_nominal_density(density):
    lay = F.corridor_flow(density, "one-way", seed=3)
    p = lay.positions
    x0, x1 = p[:, 0].min(), p[:, 0].max()
    # every human inside the corridor, none overlapping another or a wall
    assert np.all(np.abs(p[:, 1]) <= F.WIDTH_M / 2 - F.RADIUS_M)
    d = np.linalg.norm(p[:, None] - p[None], axis=-1) + np.eye(len(p)) * 9
    assert d.min() > 2 * F.RADIUS_M
    band = len(p) / ((x1 - x0) * F.WIDTH_M)
    assert band == pytest.approx(density, rel=0.1)
    rho = F.area_density(p[None], (-F.AREA_LENGTH_M / 2, F.AREA_LENGTH_M / 2), F.WIDTH_M)[0]
    assert rho == pytest.approx(density, rel=0.2)
    assert np.all(lay.directions == 1.0)
    assert 1.2 < lay.v_prefs.mean() < 1.5 and lay.v_prefs.min() >= 0.7
    assert lay.scenario.n_humans == len(p)


def test_two_way_flow_draws_both_directions_and_bad_input_is_named():
    lay = F.corridor_flow(1.0, "two-way", seed=0)
    assert 0.35 < (lay.directions > 0).mean() < 0.65
    with pytest.raises(ValueError, match="flow must be one of one-way, two-way"):
        F.corridor_flow(1.0, "three-way")
    with pytest.raises(ValueError, match="density must be a number from 0.25 to 4.5"):
        F.corridor_flow(6.0)


def test_free_walkers_are_measured_at_their_free_speed_and_a_jam_at_a_lower_one():
    # at 0.5 /m² ORCA humans, started at their free speed, keep it: the area speed is the mean
    # preferred speed of those inside, a few percent either way
    lay = F.corridor_flow(0.5, "one-way", seed=1, time_limit_s=5.0)
    frames = F.run("orca", lay)
    assert frames.shape == (21, len(lay.v_prefs), 2)
    pts = F.samples(frames, lay)
    assert len(pts) == 20 - 12 and np.all(np.abs(pts[:, 0] - 0.5) < 0.3)
    assert abs(pts[:, 1].mean() - 1.34) < 0.15
    # the point-potential social force at 3 /m² two-way barely moves
    lay = F.corridor_flow(3.0, "two-way", seed=1, time_limit_s=5.0)
    slow = F.samples(F.run("social_force", lay), lay)
    assert slow[:, 1].mean() < 0.6
