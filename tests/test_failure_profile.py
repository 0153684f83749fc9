"""The failure profile's families are what their names say (benchmarks/failure_profile.py)."""

import sys
from pathlib import Path

import numpy as np
import pytest

import risk
from envs import Scene, load_config

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import ablation  # noqa: E402
import failure_profile as fp  # noqa: E402


@pytest.fixture(scope="module")
def scene():
    return Scene(load_config())


def test_near_obstacle_paths_meet_one_cell_with_a_wall_ahead(scene):
    fam = dict(fp.near_wall(scene))
    assert list(fam) == ["straight", "reversal", "reversal_diag", "sqrt3"]
    n = fam["straight"][-1]
    assert fam["sqrt3"][-1] == n and fam["reversal"][4] == n and fam["reversal_diag"][4] == n
    moves = {k: np.diff(np.array(p), axis=0) for k, p in fam.items()}
    a = moves["straight"][0]
    assert a[2] == 0 and np.abs(a).sum() == 1 and (moves["straight"] == a).all()
    ahead = tuple(np.array(n) + a)
    assert scene.grid.occupied[ahead]  # the surface is where the approach points
    assert (moves["reversal"][:4] == a).all() and (moves["reversal"][4:] == -a).all()
    e = moves["reversal_diag"][0]
    assert e @ a == 1 and e[2] == 0 and np.abs(e).sum() == 2 and (moves["reversal_diag"][4:] == -e).all()
    d = moves["sqrt3"][0]
    assert d @ a == 1 and np.abs(d).sum() == 3 and (moves["sqrt3"] == d).all()
    ctx = scene.feature_context
    for p in fam.values():
        assert scene.grid.is_feasible(p)
        f = risk.path_features(ctx, p)
        assert (f[1:, 1] == 1.0).all() and (f[1:, 5] == 0).all()  # in view, cable free


def test_ablation_target_needs_disjoint_cis():
    lo, hi = {"ci95": [0.0, 0.1]}, {"ci95": [0.2, 0.5]}
    prof = {"near_obstacle": {"straight": lo, "reversal": hi, "reversal_diag": lo, "sqrt3": {"ci95": [0.05, 0.3]}}}
    t = ablation.target(prof)
    assert t == {"checked": True, "reversal_above_straight": True, "reversal_diag_above_straight": False,
                 "sqrt3_above_straight": False}
    assert ablation.target({}) == {"checked": False}


def test_every_turn_succeeds_in_still_air(scene):
    """Issue 27: with turbulence, localisation noise and the wake off, a turn of any angle in
    the open is flown (the vehicle lags behind its setpoint at a sharp turn and recovers):
    the turn factor is no longer made by a detector. Also the near-obstacle family: turning
    back or stopping next to a wall is flown too when nothing disturbs the flight."""
    from envs.trial import TrialRunner

    cfg = fp.profile_config(off=("turbulence", "localisation", "wake"))
    fams = fp.families(scene)
    with TrialRunner(cfg) as r:
        for fam in ("turn", "near_obstacle"):
            for label, path in fams[fam]:
                rec = r.fly_path(path, 0)
                assert rec.success, (fam, label, rec.failure_reason)


def test_the_wake_is_a_channel_of_its_own():
    assert fp.CHANNELS["wake"] == {"wake.fraction": 0.0}
    assert fp.profile_config(off=("wake",)).wake.fraction == 0.0
    assert fp.profile_config().wake.fraction > 0.0
