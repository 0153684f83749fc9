"""The simulator is pinned: a fixed set of trials gives the stored records.

The records were written by ``tests/fixtures/make_flight_records.py``. A change that moves
them changes the physics: regenerate the fixture only for an intended physics change, and
re-measure every number in the README.

Outcome, failed state, reason, physics steps and simulated time must be equal; the final
position to 1e-8 m. On the machine that wrote the records it is equal to the last bit; on
another CPU (seen: an AMD EPYC Zen 3 against the earlier machines) pybullet's and numpy's
arithmetic differ in the last bits, and after a flight of thousands of steps the position
differs by up to ~1e-11 m with every event the same. A physics change moves it by
millimetres or more.
"""

import importlib.util
import json
from pathlib import Path

import pytest

from envs import TrialRunner

_spec = importlib.util.spec_from_file_location("make_flight_records", Path(__file__).parent / "fixtures/make_flight_records.py")
_gen = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_gen)
ROOT, record_of = _gen.ROOT, _gen.record_of
STORED = json.loads(_gen.OUT.read_text())["trials"]


@pytest.fixture(scope="module")
def runner():
    r = TrialRunner(ROOT / "configs/staircase.yaml")
    yield r
    r.close()


def test_fixture_has_both_outcomes():
    assert len(STORED) == 24
    assert any(t["success"] for t in STORED) and any(not t["success"] for t in STORED)


@pytest.mark.parametrize("i", range(len(STORED)))
def test_trial_matches_stored_record(runner, i):
    t = STORED[i]
    rec = runner.fly_path([tuple(c) for c in t["cells"]], seed=t["seed"])
    got = record_of(rec)
    exact = ("success", "failed_state", "failure_reason", "physics_steps", "sim_time")
    assert {k: got[k] for k in exact} == {k: t[k] for k in exact}
    assert got["final_position"] == pytest.approx(t["final_position"], abs=1e-8, rel=0)
