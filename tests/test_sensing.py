"""The simulator's ray sensors see the scene: the camera's line of sight, the range rays and
the gap they give (envs.sim.StairSim._sense). Until 2026-12-24 no ray hit anything (the scene
bodies' collision mask left out the rays' group), so v was always 1 and the gap always twice
the ray range, and nothing failed."""

from __future__ import annotations

import numpy as np
import pybullet as p
import pytest

import envs
from envs.scene import GROUP_ENV
from envs.sim import RAY_RANGE
from envs.trial import TrialRunner
from training.collect_trials import resolve


@pytest.fixture(scope="module")
def staircase():
    scene = envs.Scene(envs.load_config(resolve("configs/staircase.yaml")))
    with TrialRunner(scene.cfg) as runner:
        runner.sim.reset(scene.start_cell, np.random.default_rng(0))
        yield scene, runner.sim


def test_a_ray_from_above_hits_the_floor(staircase):
    scene, sim = staircase
    lo, hi = scene.grid.origin, np.asarray(scene.grid.origin) + np.asarray(scene.grid.shape) * scene.grid.resolution
    x, y = (lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2
    hit = p.rayTestBatch([[x, y, hi[2] + 5]], [[x, y, lo[2] - 5]], collisionFilterMask=GROUP_ENV,
                         physicsClientId=sim.client)[0]
    assert hit[0] >= 0 and 0 < hit[2] < 1


def test_range_rays_and_gap_see_the_walls(staircase):
    scene, sim = staircase
    ctx = scene.feature_context
    free = np.argwhere(ctx.grid.viable)
    cells = free[np.random.default_rng(1).choice(len(free), 60, replace=False)]
    short = 0
    for c in cells:
        pos = tuple(scene.cell_centre(c).tolist())
        clearance, gap, _ = sim._sense(pos)
        r = np.asarray(sim.ranges)
        centre = clearance + scene.cfg.uav.radius  # the centre's distance to the nearest surface
        assert r.min() >= centre - 1e-6  # no ray ends before the nearest surface
        if centre < 0.5 * RAY_RANGE:
            short += 1
            assert r.min() < RAY_RANGE  # some ray meets a surface within range
        assert gap <= 2 * RAY_RANGE
    assert short >= 30
    assert min(sim._sense(tuple(scene.cell_centre(c).tolist()))[1] for c in cells) < RAY_RANGE


def test_camera_line_of_sight_follows_the_geometry(staircase):
    """The simulator's visibility (7 rays from the camera to the UAV and +-radius) against the
    grid's line of sight from the camera's cell on the real obstacles (the tether grid: boxes
    grown by the cable's 6 mm radius): they differ in sampling (the sphere's points, the
    camera's exact position), not in what they see."""
    import risk

    scene, sim = staircase
    ctx = scene.feature_context
    vis_grid = risk.features.visibility_field(ctx.tether_grid, ctx.camera)
    free = np.argwhere(ctx.grid.viable)
    cells = free[np.random.default_rng(2).choice(len(free), 150, replace=False)]
    sim_v = np.array([sim._sense(tuple(scene.cell_centre(c).tolist()))[2] for c in cells])
    grid_v = np.array([vis_grid[tuple(c)] for c in cells])
    assert (sim_v < 0.5).mean() > 0.2  # the camera is occluded from much of the stairwell
    assert np.abs(sim_v - grid_v).mean() < 0.1


def test_tether_bias_scales_with_occlusion_and_its_setting(tmp_path):
    """The fused estimate's tether-angle bias follows (1 - v) x loc_tether_bias x the
    estimate's error with a first-order lag of time constant loc_tau; loc_tether_bias 0
    switches it off, and outside [0, 1] it is refused by name."""
    from dataclasses import replace

    from envs.config import ConfigError, DisturbanceConfig
    from envs.disturbances import Disturbances

    err = np.array((1.2, -0.4, 0.3))
    cfg = DisturbanceConfig()
    dt = 1 / 48
    b = np.exp(-dt / cfg.loc_tau)
    for share in (1.0, 0.5, 0.0):
        for vis in (0.0, 0.25, 1.0):
            d = Disturbances(replace(cfg, loc_tether_bias=share), 1.0, 0.15, np.random.default_rng(0))
            target = (1 - vis) * share * err
            d.step(dt, 1.0, 4.0, vis, 2.0, (0.0, 0.0, 1.0), tether_error=tuple(err))
            np.testing.assert_allclose(d.bias, (1 - b) * target, atol=1e-15)  # one step of the lag
            for _ in range(int(10 * cfg.loc_tau / dt)):  # ten time constants: there
                d.step(dt, 1.0, 4.0, vis, 2.0, (0.0, 0.0, 1.0), tether_error=tuple(err))
            np.testing.assert_allclose(d.bias, target, atol=1e-4 * np.abs(err).max())
    # a bias that lasts one step is mostly smoothed out; back in view it decays
    d = Disturbances(cfg, 1.0, 0.15, np.random.default_rng(0))
    d.step(dt, 1.0, 4.0, 0.0, 2.0, (0.0, 0.0, 1.0), tether_error=tuple(err))
    assert np.abs(d.bias).max() < 0.1 * np.abs(err).max()
    d.step(dt, 1.0, 4.0, 1.0, 2.0, (0.0, 0.0, 1.0), tether_error=(0.0, 0.0, 0.0))
    np.testing.assert_allclose(d.bias, b * (1 - b) * err, atol=1e-15)
    bad = tmp_path / "bad.yaml"
    bad.write_text("disturbances:\n  loc_tether_bias: 1.5\n")
    with pytest.raises(ConfigError, match="disturbances.loc_tether_bias"):
        envs.load_config(resolve("configs/staircase.yaml"), overlay=bad)
