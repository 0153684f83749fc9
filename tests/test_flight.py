"""Continuous flight: the reference, its settings, and trials on it."""

from __future__ import annotations

import numpy as np
import pytest

from envs import reference_paths
from envs.config import ConfigError, load_config
from envs.flight import LegReference
from envs.trial import TrialRunner


def _fly_legs(ref: LegReference, legs, dt=1 / 48, steps_per_leg=None):
    out = []
    for a, b in legs:
        ref.start_leg(a, b)
        for _ in range(steps_per_leg or int(round(ref.move_time / dt))):
            out.append(ref.step(dt))
    return out


def test_straight_flight_has_no_lag_and_constant_speed():
    ref = LegReference(0.5, 0.1, [0, 0, 0])
    pts = [np.array([0.25 * k, 0, 0]) for k in range(12)]
    samples = _fly_legs(ref, list(zip(pts[:-1], pts[1:])))
    # After the start-up transient the setpoint moves at the leg speed, and it trails the
    # lattice's clock by the start-up offset only: each move's carrot starts where the
    # setpoint is, so the offset neither grows nor surges (issue 27).
    p, v, a = samples[-1]
    assert np.allclose(v, [0.5, 0, 0], atol=1e-3)
    assert np.abs(a).max() < 0.05
    ends = [samples[24 * k - 1][0][0] - pts[k][0] for k in (5, 8, 11)]
    assert -0.03 < ends[0] < 0 and np.allclose(ends, ends[0], atol=1e-3)


def test_velocity_is_continuous_and_a_reversal_asks_more_than_a_straight_leg():
    dt = 1 / 48
    a0, b0 = np.zeros(3), np.array([0.25, 0, 0])

    def peak_acc(second):
        ref = LegReference(0.5, 0.1, a0)
        s = _fly_legs(ref, [(a0, b0), (b0, b0 + 0.25 * np.array([1, 0, 0])), (b0 + 0.25 * np.array([1, 0, 0]),
                                                                              b0 + 0.25 * np.array([1, 0, 0]) + second)])
        vel = np.array([v for _, v, _ in s])
        jumps = np.linalg.norm(np.diff(vel, axis=0), axis=1).max()
        return np.linalg.norm(np.array([a for _, _, a in s[-24:]]), axis=1).max(), jumps

    straight, j1 = peak_acc(np.array([0.25, 0, 0]))
    turn90, j2 = peak_acc(np.array([0, 0.25, 0]))
    reverse, j3 = peak_acc(np.array([-0.25, 0, 0]))
    assert straight < 0.1 < turn90 < reverse
    # |dv| per control step stays at most a_peak * dt: no jump in the setpoint velocity.
    assert max(j1, j2, j3) <= reverse * dt + 1e-9
    # A reversal at 0.5 m/s asks about 2 v / tau = 10 m/s^2 (the vehicle has 5.4).
    assert 5.4 < reverse < 11.0


def test_the_setpoint_parks_at_the_end_of_a_leg():
    ref = LegReference(0.5, 0.1, [0, 0, 0])
    _fly_legs(ref, [(np.zeros(3), np.array([0.25, 0.25, 0.25]))], steps_per_leg=200)
    assert ref.parked
    assert np.allclose(ref.p, [0.25, 0.25, 0.25], atol=1e-4) and np.allclose(ref.v, 0, atol=1e-4)


@pytest.mark.parametrize(
    "override, key",
    [({"sim.move_time": 0.0}, "sim.move_time"), ({"sim.move_time": -1.0}, "sim.move_time"),
     ({"sim.acceptance_radius": 0.3}, "sim.acceptance_radius"), ({"sim.acceptance_radius": 0.0}, "sim.acceptance_radius"),
     ({"sim.reference_tau": 0.0}, "sim.reference_tau"), ({"disturbances.snag_hold": 0.0}, "disturbances.snag_hold")],
)
def test_bad_flight_settings_name_the_key(override, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_config(**override)


@pytest.mark.parametrize("key", ["sim.flight", "sim.cruise_speed", "disturbances.turn_gain", "disturbances.accel_gain",
                                 "disturbances.tether_bias", "disturbances.snag_release_rate", "failure.contact_time"])
def test_settings_of_the_old_simulator_are_refused_by_name(key, tmp_path):
    with pytest.raises(ConfigError, match="'" + key.replace(".", r"\.") + "' was removed"):
        load_config(**{key: 0.0})
    section, name = key.split(".")
    f = tmp_path / "old.yaml"
    f.write_text(f"{section}:\n  {name}: 0.0\n")
    with pytest.raises(ConfigError, match="'" + key.replace(".", r"\.") + "' was removed"):
        load_config(overlay=f)


def test_a_missing_overlay_is_named():
    with pytest.raises(ConfigError, match="overlay file nope.yaml does not exist"):
        load_config(overlay="nope.yaml")


@pytest.fixture(scope="module")
def runner():
    with TrialRunner() as r:
        yield r


def test_trials_are_seeded_and_pass_through_their_states(runner):
    path = reference_paths(runner.scene)["green"]
    a, b = runner.fly_path(path, 3), runner.fly_path(path, 3)
    assert (a.success, a.failed_state, a.failure_reason, a.sim_time) == (b.success, b.failed_state, b.failure_reason, b.sim_time)
    assert np.array_equal(a.final_position, b.final_position)
    # No state but the last is settled: a move but the last ends about when its carrot
    # arrives (move_time; later at a turn, and the fix is loc_latency old), at speed. In calm
    # air, so that no seed's gust ends the flight first.
    with TrialRunner(load_config(**{"disturbances.turbulence_level": 0.0})) as calm:
        sim = calm.sim
        assert sim.reset(path[0], np.random.default_rng(3)) is None
        moves = [sim.fly_to(c, final=False) for c in path[1:-1]]
        assert all(m.reason is None for m in moves), [m.reason for m in moves]
        times = np.array([m.time for m in moves])
        assert np.median(times) < calm.cfg.sim.move_time + 0.3 and times.max() < 2.0, times


def test_a_reached_state_keeps_its_speed(runner):
    sim = runner.sim
    path = reference_paths(runner.scene)["green"]
    assert sim.reset(path[0], np.random.default_rng(0)) is None
    res = sim.fly_to(path[1], final=False)
    assert res.reason is None
    assert np.linalg.norm(sim.state.vel) > 0.2  # passed through, not stopped
    d = np.linalg.norm(sim.est_pos - sim.scene.cell_centre(path[1]))
    assert d < runner.cfg.sim.acceptance_radius


def test_tether_contact_is_an_attribution_of_the_physical_state(runner):
    sim = runner.sim
    path = reference_paths(runner.scene)["green"]
    sim.reset(path[0], np.random.default_rng(0))
    assert sim._tether_bound(snagged=True, touching=False)
    sim.tether_error = np.array([0.0, 0.0, 0.0])
    assert not sim._tether_bound(snagged=False, touching=True)
    sim.tether_error = np.array([0.0, 0.3, 0.0])
    assert sim._tether_bound(snagged=False, touching=True)
    assert not sim._tether_bound(snagged=False, touching=False)


def test_env_carries_velocity_from_step_to_step_and_is_seeded():
    import gymnasium as gym

    import envs  # noqa: F401

    cfg = load_config()
    moves = [tuple(m) for m in gym.make("TetheredStair-v0", config=cfg).unwrapped.moves.tolist()]
    a = moves.index((1, 0, 0))  # the first legs of the green path: +x, level

    def run():
        env = gym.make("TetheredStair-v0", config=cfg)
        obs, _ = env.reset(seed=5)
        out = [obs]
        for _ in range(2):
            obs, _, term, _, info = env.step(a)
            out.append(obs)
            assert not term, info
        env.close()
        return np.array(out)

    o1, o2 = run(), run()
    assert np.array_equal(o1, o2)
    assert np.linalg.norm(o1[1, 3:6]) > 0.2  # still moving after a step that was not the goal


def test_gap_is_the_narrowest_opposite_ray_pair():
    """StairSim._sense writes the gap out pair by pair; it must be the pairs of _OPPOSITE_PAIRS,
    and every pair must be two opposite directions."""
    import inspect

    import numpy as np

    from envs import sim as S

    for i, j in S._OPPOSITE_PAIRS:
        assert np.allclose(S.RAY_DIRECTIONS[i], -S.RAY_DIRECTIONS[j])
    src = inspect.getsource(S.StairSim._sense)
    written = {tuple(int(k) for k in m) for m in __import__("re").findall(r"r\[(\d+)\] \+ r\[(\d+)\]", src)}
    assert written == set(S._OPPOSITE_PAIRS)
