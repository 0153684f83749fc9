"""The vehicle's own wake (envs/wake.py) and the event detectors of issue 27 (envs/failure.py)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from envs.config import ConfigError, FailureConfig, WakeConfig, load_config
from envs.failure import FailureDetector, SwingCounter
from envs.wake import Wake, induced_velocity

DT = 1.0 / 48
MG = 9.81


def _hover(cfg: WakeConfig, clearance: float, seconds: float = 8.0, pos=(0.0, 0.0, 0.0), wake=None) -> float:
    w = wake or Wake(cfg, DT, MG)
    felt, t = 0.0, 0.0
    for i in range(int(seconds / DT)):
        t = i * DT
        felt = w.step(t, pos, MG, clearance)
    w.t_last = t
    return felt


def test_induced_velocity_is_momentum_theory():
    # 1 kg on four 0.062 m rotors: sqrt(9.81 / (2 1.2 0.048)) = 9.2 m/s (the 5-9 m/s band's top).
    assert induced_velocity(MG, 1.2, 0.048) == pytest.approx(9.23, abs=0.01)
    assert induced_velocity(-1.0, 1.2, 0.048) == 0.0


@pytest.mark.parametrize("clearance", [0.0, 0.2, 2.0])
def test_a_hover_feels_its_wash_as_the_steady_state_says(clearance):
    """Hovering in one place, the felt wash settles at u0 exp(-min_age / tau), whatever the
    shedding rate (the dt_shed / tau weight), held longer next to a surface."""
    cfg = WakeConfig(ring=512)
    u0 = cfg.fraction * induced_velocity(MG, cfg.air_density, cfg.disc_area)
    tau = cfg.free_decay + cfg.held_decay * math.exp(-clearance / cfg.hold_scale)
    # The discrete sum over the parcels of age >= min_age, all at the vehicle (a geometric series).
    w = Wake(cfg, DT, MG)
    got = _hover(cfg, clearance, wake=w)
    born = w.born[np.isfinite(w.born)]
    ages = born.max() - born  # the felt wash is updated at each shedding and held between
    ages = ages[ages >= cfg.min_age]
    expect = u0 * -math.expm1(-w.dt_shed / tau) * np.exp(-ages / tau).sum()
    assert got == pytest.approx(expect, rel=0.02)
    # The continuous limit, up to where the first parcel older than min_age falls (a shedding
    # interval's phase: exp(-dt_shed / tau), 0.66 in free air, 0.97 against a wall).
    first = ages.min()
    assert first == pytest.approx(cfg.min_age, abs=w.dt_shed)
    assert got == pytest.approx(u0 * math.exp(-first / tau), rel=0.01)
    finer = _hover(dataclasses.replace(cfg, shed_interval=DT), clearance)
    assert finer == pytest.approx(u0 * math.exp(-cfg.min_age / tau), rel=1 - math.exp(-DT / tau) + 0.01)


def test_a_surface_holds_the_wash():
    cfg = WakeConfig()
    assert _hover(cfg, 0.0) > 4 * _hover(cfg, 2.0)


def _line(cfg: WakeConfig, back: bool, speed: float = 0.5, clearance: float = 0.05) -> float:
    """Fly 0.5 m along x at ``speed``, then either carry on or turn back; the largest wash felt
    on the second half."""
    w = Wake(cfg, DT, MG)
    t, x, most = 0.0, 0.0, 0.0
    n = int(0.5 / speed / DT)
    for i in range(2 * n):
        v = speed if (i < n or not back) else -speed
        x += v * DT
        felt = w.step(t, (x, 0.0, 0.0), MG, clearance)
        if i >= n:
            most = max(most, felt)
        t += DT
    return most


def test_flying_back_into_the_wake_feels_more_than_flying_on():
    """A reversal returns into the wash the vehicle just shed; a straight line leaves it behind."""
    cfg = WakeConfig()
    assert _line(cfg, back=True) > 1.5 * _line(cfg, back=False)


def test_the_ring_is_fixed_size_and_overwrites_the_oldest():
    cfg = WakeConfig(ring=4, shed_interval=DT)
    w = Wake(cfg, DT, MG)
    for i in range(10):
        w.step(i * DT, (float(i), 0.0, 0.0), MG, 1.0)
    assert w.pos.shape == (4, 3)
    assert sorted(w.pos[:, 0].tolist()) == [6.0, 7.0, 8.0, 9.0]


def test_no_fraction_no_wake():
    w = Wake(WakeConfig(fraction=0.0), DT, MG)
    assert not w.active and w.step(1.0, (0, 0, 0), MG, 0.0) == 0.0


def test_the_wake_reads_no_lattice_feature():
    """Its inputs are the time, the true position, the thrust and the true clearance."""
    import inspect

    params = list(inspect.signature(Wake.step).parameters)
    assert params == ["self", "t", "pos", "thrust", "clearance"]


@pytest.mark.parametrize("key, value, what", [
    ("wake.free_decay", -1.0, "wake.free_decay"),
    ("wake.held_decay", -0.5, "wake.held_decay"),
    ("wake.ring", 0, "wake.ring"),
    ("wake.fraction", -0.1, "wake.fraction"),
    ("wake.shed_interval", 0.0, "wake.shed_interval"),
    ("failure.near_collision_margin", 0.3, "failure.near_collision_margin"),
    ("failure.near_collision_margin", -0.01, "failure.near_collision_margin"),
    ("failure.oscillation_swings", 1, "failure.oscillation_swings"),
    ("failure.detectors", ["wobble"], "failure.detectors"),
    ("sim.reference_max_accel", 0.0, "sim.reference_max_accel"),
])
def test_bad_settings_are_named(key, value, what):
    with pytest.raises(ConfigError, match=what.replace(".", r"\.")):
        load_config(**{key: value})


@pytest.mark.parametrize("old", ["failure.max_tracking_error", "failure.oscillation_time"])
def test_the_tracking_error_detector_is_gone(old):
    with pytest.raises(ConfigError, match="tracking-error detector"):
        load_config(**{old: 1.0})


def test_swing_counter_counts_reversals_not_jitter():
    t = np.arange(0, 3, DT)
    s = SwingCounter(0.3)
    assert sum(s.update(v) for v in 0.2 * np.sin(2 * np.pi * t)) >= 4  # 0.4 rad p-p at 1 Hz
    s = SwingCounter(0.3)
    assert sum(s.update(v) for v in 0.1 * np.sin(2 * np.pi * t)) == 0  # 0.2 p-p: jitter
    s = SwingCounter(0.3)
    assert sum(s.update(v) for v in np.r_[np.linspace(0, 0.5, 30), np.linspace(0.5, 0.0, 30)]) == 1


def test_detectors_are_events_in_order_and_switchable():
    cfg = FailureConfig()
    d = FailureDetector(cfg, move_timeout=5.0)
    free = (0.0, 0.0)
    assert d.update(DT, set(), 0.1, free, 1.0) is None
    assert d.update(DT, {"wall", "railing"}, 0.1, free, 0.0) == "collision_railing"
    assert d.update(DT, {"wall"}, 0.1, free, 0.0) == "collision_wall"
    assert d.update(DT, set(), 0.1, free, cfg.near_collision_margin / 2) == "near_collision"
    assert d.update(DT, set(), cfg.max_tilt + 0.1, free, 1.0) == "loss_of_control"
    off = FailureDetector(dataclasses.replace(cfg, detectors=()), move_timeout=5.0)
    assert off.update(DT, set(), cfg.max_tilt + 0.1, free, 0.001) is None
    assert off.update(DT, {"wall"}, 0.0, free, 0.0) == "collision_wall"  # contacts are always on
    slow = FailureDetector(cfg, move_timeout=0.1)
    assert [slow.update(0.06, set(), 0.0, free, 1.0) for _ in range(2)] == [None, "stuck"]


def test_oscillation_detector_needs_sustained_swings():
    cfg = dataclasses.replace(FailureConfig(), detectors=("oscillation",))
    d = FailureDetector(cfg, move_timeout=100.0)
    t = np.arange(0, 4, DT)
    lean = 0.4 * np.sin(2 * np.pi * 1.5 * t)  # 0.8 rad p-p at 1.5 Hz
    reasons = [d.update(DT, set(), 0.1, (float(v), 0.0), 1.0) for v in lean]
    first = next(i for i, r in enumerate(reasons) if r is not None)
    assert reasons[first] == "oscillation" and 0.5 < t[first] < 2.5
    one = FailureDetector(cfg, move_timeout=100.0)  # one large lean and back: no oscillation
    bump = np.r_[np.linspace(0, 0.7, 20), np.linspace(0.7, 0, 20), np.zeros(100)]
    assert all(one.update(DT, set(), 0.1, (float(v), 0.0), 1.0) is None for v in bump)
