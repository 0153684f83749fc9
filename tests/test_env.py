"""Tests of the TetheredStair-v0 simulator: scene/grid agreement, controller, tether,
failure reasons, trial API, the gymnasium env, bad inputs, determinism."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pybullet as p
import pytest

import envs
import risk
from envs.config import ConfigError, load_config
from envs.controller import CascadedPID, quat_to_matrix
from envs.scene import Scene, build_bodies
from envs.trial import TrialRunner

QUIET = {
    "disturbances.turbulence_base": 0.0, "disturbances.turbulence_wall": 0.0, "disturbances.turbulence_gap": 0.0,
    "disturbances.loc_noise_base": 0.0, "disturbances.loc_noise_vis": 0.0, "disturbances.vel_noise": 0.0,
    "disturbances.snag_rate": 0.0, "disturbances.tether_sway": 0.0, "disturbances.loc_noise_range": 0.0,
}


@pytest.fixture(scope="module")
def runner():
    r = TrialRunner()
    yield r
    r.close()


@pytest.fixture(scope="module")
def quiet_runner():
    r = TrialRunner(load_config(**QUIET))
    yield r
    r.close()


@pytest.fixture(scope="module")
def contact_runner():
    """Quiet, and without the near-collision abort, so a flight at an obstacle ends in its contact."""
    r = TrialRunner(load_config(**QUIET, **{"failure.detectors": ["loss_of_control"]}))
    yield r
    r.close()


# -- scene and grid ---------------------------------------------------------------------------
@pytest.mark.parametrize("which", ["grid", "tether_grid"])
def test_grid_agrees_with_pybullet_scene(which):
    """Both tessellations are exact: the UAV's grid (boxes grown by the UAV radius) and the
    tether's (grown by the cable radius)."""
    cfg = load_config()
    scene = Scene(cfg)
    g = getattr(scene, which)
    radius = cfg.uav.radius if which == "grid" else cfg.tether.link_radius
    c = p.connect(p.DIRECT)
    try:
        build_bodies(scene, c)
        probe = p.createMultiBody(0, p.createCollisionShape(p.GEOM_SPHERE, radius=radius, physicsClientId=c),
                                  -1, [0, 0, 0], physicsClientId=c)
        p.performCollisionDetection(physicsClientId=c)
        idx = np.argwhere(np.ones(g.shape, bool))
        rng = np.random.default_rng(0)
        for cell in idx[rng.choice(len(idx), 600, replace=False)]:
            lo = np.asarray(g.origin) + cell * g.resolution
            if g.occupied[tuple(cell)]:
                # Occupied: the cell inflated by the radius overlaps a scene body.
                # Exact: some box within the radius of the cell (a probe box of the
                # cell's size grown by the radius touches a scene body).
                box = p.createMultiBody(0, p.createCollisionShape(p.GEOM_BOX, halfExtents=[g.resolution / 2 + radius - 1e-3] * 3, physicsClientId=c), -1, (lo + g.resolution / 2).tolist(), physicsClientId=c)
                touching = [b for b in range(probe) if p.getClosestPoints(box, b, 0.0, physicsClientId=c)]
                p.removeBody(box, physicsClientId=c)
                assert touching, f"occupied cell {cell} overlaps nothing"
            else:
                # Free: a sphere of the radius anywhere in the cell (centre and corners) touches nothing.
                for pt in [lo + g.resolution / 2] + [lo + g.resolution * np.array(k) for k in np.ndindex(2, 2, 2)]:
                    p.resetBasePositionAndOrientation(probe, pt.tolist(), [0, 0, 0, 1], physicsClientId=c)
                    for body in range(p.getNumBodies(physicsClientId=c)):
                        if body == probe:
                            continue
                        cps = p.getClosestPoints(probe, body, 0.0, physicsClientId=c)
                        assert not [q for q in cps if q[8] < -1e-6], f"free cell {cell} touches body {body} at {pt}"
    finally:
        p.disconnect(physicsClientId=c)


def test_tether_grid_holds_the_thin_obstacles_inside_the_uav_grid():
    """The tether's grid (boxes grown by the cable radius) keeps every box, thin railings
    included, lies inside the UAV's grid with fewer cells, and is what the taut tether of
    the feature context wraps around (its exactness: test_grid_agrees_with_pybullet_scene)."""
    s = Scene(load_config())
    t, g = s.tether_grid, s.grid
    assert (t.shape, t.resolution, t.origin) == (g.shape, g.resolution, g.origin)
    assert not np.any(t.occupied & ~g.occupied)
    assert t.occupied.sum() < g.occupied.sum()
    for b in s.boxes:
        idx = g.world_to_index(b.centre)
        if g.in_bounds(idx):
            assert t.occupied[idx], f"{b.kind} box at {b.centre} lost from the tether grid"
    assert s.feature_context.tether_grid is t
    assert s.feature_context.tether.grid is t


def test_special_points_are_free_and_grid_shape():
    s = Scene(load_config())
    assert s.grid.shape == (16, 16, 24)
    for cell in [s.start_cell, s.goal_cell, *s.viewpoint_cells.values()]:
        assert s.grid.is_viable(cell)
    assert set(s.viewpoint_cells) == {"red", "green"}


def test_visibility_is_not_the_tether_contact_feature():
    """The camera sits off the tether anchor, so a blocked line of sight and a wrapped tether
    are different events: both "tether over an edge in full view" and "occluded with a
    straight tether" occur among the free cells (with the camera at the anchor they coincide)."""
    sc = Scene(load_config())
    g, ctx = sc.grid, sc.feature_context
    assert not np.allclose(sc.camera, sc.anchor)
    free = np.argwhere(g.viable)
    anchor = np.broadcast_to(np.asarray(g.world_to_cell(sc.anchor), float), free.shape)
    wrapped = ~g.segments_free(free.astype(float), anchor)
    vis = ctx.visibility[tuple(free.T)]
    assert np.sum(wrapped & (vis == 1.0)) >= 50
    assert np.sum(~wrapped & (vis < 1.0)) >= 1


def test_bad_config_values_name_the_key(tmp_path):
    with pytest.raises(ConfigError, match="uav.mass"):
        load_config(**{"uav.mass": -1.0})
    with pytest.raises(ConfigError, match="sim.control_hz"):
        load_config(**{"sim.control_hz": 50})
    with pytest.raises(ConfigError, match="uav.mas"):
        load_config(**{"uav.mas": 1.0})
    bad = tmp_path / "bad.yaml"
    bad.write_text("tether:\n  link_length: -0.3\n")
    with pytest.raises(ConfigError, match="tether.link_length"):
        load_config(bad)
    with pytest.raises(ConfigError, match="scene.start"):
        Scene(load_config(**{"scene.start": [0.05, 0.05, 0.05]}))


# -- controller --------------------------------------------------------------------------------
def test_controller_hover_and_correction():
    cfg = load_config()
    ctl = CascadedPID(cfg.controller, cfg.uav, 1 / 48)
    rot = np.eye(3)
    out = ctl.compute(np.zeros(3), np.zeros(3), rot, np.zeros(3), np.zeros(3))
    assert out.thrust == pytest.approx(cfg.uav.mass * 9.81, rel=1e-6)
    assert np.allclose(out.torque, 0)
    ctl.reset()
    out = ctl.compute(np.zeros(3), np.zeros(3), rot, np.zeros(3), np.array([1.0, 0, 0]))
    assert out.torque[1] > 0  # pitch towards +x
    assert 0 < out.tilt_cmd <= cfg.controller.max_tilt + 1e-9


def test_quat_to_matrix_matches_pybullet():
    q = p.getQuaternionFromEuler([0.3, -0.2, 1.0])
    assert np.allclose(quat_to_matrix(q), np.array(p.getMatrixFromQuaternion(q)).reshape(3, 3))


# -- flights -----------------------------------------------------------------------------------
def _straight(start, n, step=(1, 0, 0)):
    return [tuple(int(v) for v in np.add(start, np.multiply(k, step))) for k in range(n)]


def test_quiet_short_path_succeeds_and_record_fields(quiet_runner):
    path = _straight(quiet_runner.scene.start_cell, 5)
    rec = quiet_runner.fly_path(path, seed=0)
    assert rec.success and rec.failed_state is None and rec.failure_reason is None
    assert rec.features.shape == (5, 6)
    assert np.allclose(rec.features, risk.path_features(quiet_runner.scene.feature_context, path))
    assert rec.config_hash == envs.config_hash(quiet_runner.cfg) and rec.seed == 0
    assert np.linalg.norm(rec.final_position - quiet_runner.grid.cell_to_world(path[-1])) < 0.2
    assert rec.physics_steps % (240 // 48) == 0 and rec.physics_steps > 0
    d = rec.to_dict()
    assert d["path"][0] == list(path[0])


def test_tether_pays_out_and_reels_in(quiet_runner):
    # Out-and-back flight: the spool pays cable out on the way out and reels it back in
    # (links are taken in) on the way back.
    sim = quiet_runner.sim
    start = quiet_runner.scene.start_cell
    out = _straight(start, 9)
    assert sim.reset(start, np.random.default_rng(0)) is None
    n0, l0 = len(sim.tether.links), sim.tether.length
    for cell in out[1:]:
        assert sim.fly_to(cell).reason is None
    n_far, l_far = len(sim.tether.links), sim.tether.length
    assert l_far > l0 + 1.2 and n_far >= n0 + 3
    for cell in out[-2::-1]:
        assert sim.fly_to(cell).reason is None
    n_back, l_back = len(sim.tether.links), sim.tether.length
    assert n_back <= n0 + 1 and l_back < l_far - 1.2
    straight = np.linalg.norm(sim.state.pos - quiet_runner.scene.anchor)
    assert abs(l_back - sim.tether.target_length(straight)) < 0.3


def test_reference_paths_fit_the_scene():
    refs = envs.reference_paths()
    sc = Scene(load_config())
    ctx = sc.feature_context
    assert set(refs) == {"red", "red_direct", "green", "green_direct"}
    for name, path in refs.items():
        assert path[0] == sc.start_cell and path[-1] == sc.viewpoint_cells[name.split("_")[0]]
    for vp in ("red", "green"):
        good, direct = (risk.path_features(ctx, refs[k]) for k in (vp, f"{vp}_direct"))
        # between the shared start and viewpoint, the good path keeps more clearance
        assert good[1:-1, 0].min() > direct[1:-1, 0].min()
    with pytest.raises(ValueError, match="does not"):
        envs.reference_paths(load_config(**{"scene.start": [0.875, 2.125, 4.625]}))


def test_same_seed_same_outcome_different_seeds_differ(runner):
    path = envs.reference_paths(runner.scene)["green"]
    a = runner.fly_path(path, seed=3)
    b = runner.fly_path(path, seed=3)
    assert (a.success, a.failed_state, a.failure_reason) == (b.success, b.failed_state, b.failure_reason)
    assert np.array_equal(a.final_position, b.final_position)
    outcomes = {(r.failed_state, r.failure_reason, tuple(np.round(r.final_position, 3))) for r in (runner.fly_path(path, s) for s in range(4))}
    assert len(outcomes) > 1


# -- failure reasons, each provoked by a path built for it --------------------------------------
def _fly_at_wall(runner):
    # Fly at the wall x = 4: the last free column is x index 14; index 15 is inside the wall's inflation.
    sc = runner.scene
    start = (12, 12, 18)
    assert sc.grid.is_viable(start)
    sim = runner.sim
    sim.reset(start, np.random.default_rng(0))
    res = None
    for k in range(1, 6):
        res = sim.fly_to((start[0] + k, 12, 18))
        if res.reason:
            break
    return res, sim


def test_collision_wall(contact_runner):
    res, sim = _fly_at_wall(contact_runner)
    assert res.reason == "collision_wall"


def test_near_collision_aborts_before_the_contact(quiet_runner):
    """Issue 27: with the default detectors the same flight is aborted as a near-collision,
    while the vehicle's surface is still clear of the wall (and closer than the margin)."""
    res, sim = _fly_at_wall(quiet_runner)
    assert res.reason == "near_collision"
    clearance = sim.scene.clearance(sim.state.pos) - sim.cfg.uav.radius
    assert 0.0 < clearance < sim.cfg.failure.near_collision_margin + 0.02  # one control step at < 1 m/s


def test_collision_railing(contact_runner):
    # Fly down through the level-2 railing's top rail (x = 1.0, z = 3.9).
    sim = contact_runner.sim
    start = (4, 8, 18)
    sim.reset(start, np.random.default_rng(0))
    res = None
    for k in range(1, 8):
        res = sim.fly_to((4, 8, 18 - k))
        if res.reason:
            break
    assert res.reason == "collision_railing"


def test_a_lag_behind_the_setpoint_is_no_failure():
    # Issue 27: diagonal reversals in the open middle, far from any surface, no disturbance
    # at all. The vehicle falls behind its setpoint at every reversal (until issue 27 a
    # tracking error above 0.35 m for 0.4 s failed it as "oscillation"); in free air it
    # recovers, so the flight succeeds.
    r = TrialRunner(load_config(**QUIET, **{"wake.fraction": 0.0}))
    try:
        zig = [(7, 8, 19), (8, 9, 19)] * 4
        assert all(r.fly_path(zig, k).success for k in range(2))
    finally:
        r.close()


def test_oscillation_is_the_vehicle_rocking():
    # The optional oscillation detector: an attitude loop with almost no damping rocks the
    # vehicle by itself in still air; the detector sees the attitude swing against what the
    # controller commanded, not a distance to the setpoint.
    # (The tilt limit is off here: this loop, left to itself, also tilts past it soon after.)
    on = {"failure.detectors": ["near_collision", "oscillation"]}
    r = TrialRunner(load_config(**QUIET, **on, **{"wake.fraction": 0.0, "controller.att_kd": [3.0, 3.0, 3.0]}))
    try:
        rec = r.fly_path(_straight(r.scene.start_cell, 4), 0)
        assert rec.failure_reason == "oscillation"
    finally:
        r.close()


def test_stuck():
    # A UAV too weak to climb fast enough against its tether cannot finish the state in time.
    r = TrialRunner(load_config(**QUIET, **{"sim.move_timeout": 0.6, "controller.pos_kp": [0.5, 0.5, 0.5],
                                            "controller.pos_ki": [0.0, 0.0, 0.0]}))
    try:
        rec = r.fly_path(_straight(r.scene.start_cell, 4), 0)
        assert rec.failure_reason == "stuck" and rec.failed_state == 1
    finally:
        r.close()


RAIL_WRAP = ((2, 8, 18), (3, 8, 18), (4, 8, 18), (5, 8, 17), (6, 8, 16), (7, 8, 15), (8, 8, 14), (8, 8, 13),
             (8, 8, 12), (8, 8, 11), (8, 8, 10))
"""Level over the level-2 railing, then down the well to (8, 8, 10): the taut tether comes to rest on
the railing's top rail from state 7 (the green reference path before the viewpoints moved, 2026-12-24)."""


def test_tether_contact():
    # Provoking path, no disturbance but snags: over the level-2 railing (the taut tether then
    # rests on its top rail), down the well to the green viewpoint, then back and forth below
    # the rail. With the default snags (mean holding force 2 N) the UAV pulls the cable free
    # and the flight succeeds; a snag that holds far more than the thrust margin (11.8 N) pins
    # the UAV through the cable, and the failure that follows is labelled tether_contact.
    calm = {k: v for k, v in QUIET.items() if k != "disturbances.snag_rate"}
    path = list(RAIL_WRAP)
    y = [7, 6, 5, 6, 7, 8, 9, 8, 7, 6, 5, 6, 7, 8]
    path = path + [(8, v, 10) for v in y]
    r = TrialRunner(load_config(**calm))
    try:
        ctx = r.scene.feature_context
        assert risk.path_features(ctx, path)[-len(y) :, 5].min() >= 1  # the taut tether wraps the rail
        assert all(r.fly_path(path, k).success for k in range(2))
    finally:
        r.close()
    r = TrialRunner(load_config(**calm, **{"disturbances.snag_rate": 5.0, "disturbances.snag_hold": 50.0}))
    try:
        recs = [r.fly_path(path, k) for k in range(2)]
        assert [rec.failure_reason for rec in recs] == ["tether_contact"] * 2
        # only once the cable reaches the rail: the taut model's contact begins at state 7, the
        # simulated (sagging) cable touches a state or two before it
        assert all(rec.failed_state >= 5 for rec in recs)
    finally:
        r.close()


def test_move_contact_time_follows_the_cable(quiet_runner):
    """MoveResult.contact_time is the part of a move with the cable on the scene: zero while
    the taut tether of the features runs free, most of the move once it wraps the rail."""
    sim = quiet_runner.sim
    path = list(RAIL_WRAP)
    contacts = risk.path_features(quiet_runner.scene.feature_context, path)[:, 5]
    assert contacts[1] == 0 and contacts[-1] >= 1
    assert sim.reset(path[0], np.random.default_rng(0)) is None
    moves = [sim.fly_to(c) for c in path[1:]]
    assert all(m.reason is None and 0.0 <= m.contact_time <= m.time + 1e-9 for m in moves)
    free = [m.contact_time for m, c in zip(moves, contacts[1:]) if c == 0]
    assert free[:3] == [0.0, 0.0, 0.0]
    assert moves[-1].contact_time > 0.5 * moves[-1].time
    assert sim.contact_time == pytest.approx(sum(m.contact_time for m in moves), abs=1e-9)  # none at the start
    # link_seconds counts links: zero without contact, at least contact_time with it (one
    # link or more touching), at most all links for the whole move.
    n_links = len(sim.tether.links)
    assert all(m.contact_time - 1e-9 <= m.link_seconds <= n_links * m.contact_time + 1e-9 for m in moves)
    assert all(m.link_seconds == 0.0 for m in moves if m.contact_time == 0.0)
    assert moves[-1].link_seconds >= moves[-1].contact_time > 0
    assert sim.link_seconds == pytest.approx(sum(m.link_seconds for m in moves), abs=1e-9)


# -- bad inputs ---------------------------------------------------------------------------------
def test_bad_paths(runner):
    s = runner.scene.start_cell
    with pytest.raises(ValueError, match="states 0 and 1"):
        runner.fly_path([s, (s[0] + 2, s[1], s[2])], seed=0)
    with pytest.raises(ValueError, match="state 1"):
        runner.fly_path([s, (0, 0, 0)], seed=0)
    with pytest.raises(ValueError, match="seed"):
        runner.fly_path([s], seed=1.5)


# -- gymnasium env ------------------------------------------------------------------------------
def test_env_checkers_pass_without_warnings():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # The checker also builds a render_mode="human" env; headless, that one says no window
        # will open (test_human_render_without_a_display_warns), which is not a contract problem.
        warnings.filterwarnings("ignore", message='render_mode="human" needs a display')
        env = gym.make("TetheredStair-v0")
        check_env(env.unwrapped)
        sb3_check(env.unwrapped, warn=True)
        env.close()
        env.close()


def test_env_registration_and_info():
    env = gym.make("TetheredStair-v0")
    assert env.spec.max_episode_steps == envs.MAX_EPISODE_STEPS
    assert env.action_space.n == 26
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert set(info) >= {"state_index", "failure_reason", "tether_length", "tether_contacts", "features", "cost"}
    move = (1, 0, 0)
    a = int(np.flatnonzero((env.unwrapped.moves == move).all(axis=1))[0])
    obs, rew, term, trunc, info = env.step(a)
    assert env.observation_space.contains(obs) and not trunc
    if info["failure_reason"] is None:
        assert info["state_index"] == 1
        expected = risk.path_features(env.unwrapped.scene.feature_context, [(2, 8, 18), (3, 8, 18)])[-1]
        assert np.allclose(info["features"], expected)
    env.close()


def test_env_bad_actions_and_options():
    env = gym.make("TetheredStair-v0").unwrapped
    env.reset(seed=0)
    for bad in (np.nan, -1, 26, 2.5, "x"):
        with pytest.raises(ValueError):
            env.step(bad)
    with pytest.raises(ValueError, match="start"):
        env.reset(seed=0, options={"start": (0, 0, 0)})
    with pytest.raises(ValueError, match="unknown"):
        env.reset(seed=0, options={"begin": (2, 8, 18)})
    env.close()


def test_env_goal_reward_and_determinism():
    def run(seed):
        env = gym.make("TetheredStair-v0").unwrapped
        obs, _ = env.reset(seed=seed, options={"start": (2, 8, 18), "goal": (4, 8, 18)})
        a = int(np.flatnonzero((env.moves == (1, 0, 0)).all(axis=1))[0])
        trace = [obs]
        out = None
        for _ in range(2):
            obs, rew, term, trunc, info = env.step(a)
            trace.append(obs)
            out = (rew, term, info["failure_reason"], info["cost"])
            if term:
                break
        env.close()
        return np.array(trace), out

    t1, o1 = run(5)
    t2, o2 = run(5)
    assert np.array_equal(t1, t2) and o1 == o2
    rew, term, reason, cost = o1
    assert term
    assert (rew, cost) == ((1.0, 0.0) if reason is None else (0.0, 1.0))


def test_two_envs_in_one_process():
    e1, e2 = gym.make("TetheredStair-v0"), gym.make("TetheredStair-v0")
    o1, _ = e1.reset(seed=1)
    o2, _ = e2.reset(seed=1)
    assert np.array_equal(o1, o2)
    e1.close()
    o3, _ = e2.reset(seed=1)
    assert np.array_equal(o2, o3)
    e2.close()


def test_rgb_array_render():
    env = gym.make("TetheredStair-v0", render_mode="rgb_array")
    env.reset(seed=0)
    img = env.render()
    assert img.shape == (240, 320, 3) and img.dtype == np.uint8 and img.std() > 1
    env.close()


def test_human_render_without_a_display_warns(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    with pytest.warns(RuntimeWarning, match="needs a display"):
        env = gym.make("TetheredStair-v0", render_mode="human")
    env.close()
