"""benchmarks/separable.py: the best flown route per task against a baseline planner's CI."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import separable  # noqa: E402

from training.metrics import wilson_interval  # noqa: E402


def _files(tmp_path, rounds, tasks):
    r, e = tmp_path / "rounds.json", tmp_path / "results.json"
    r.write_text(json.dumps(rounds))
    e.write_text(json.dumps({"tasks": tasks, "config": {}}))
    return str(r), str(e)


def _argv(rounds, results):
    return [rounds, "--results", results]


def _row(task, kind, h, observed, trials):
    return {"task": task, "kind": kind, "path_hash": h, "observed": observed, "trials": trials}


def _method(successes, trials=200, path=True):
    d = {"trials": trials, "successes": successes, "predicted_risk": 0.1 if path else None}
    if path:
        d["path"] = [[0, 0, 0]]
    return d


@pytest.mark.parametrize("s_b, n_b, n", [(160, 200, 200), (107, 200, 200), (30, 60, 500), (199, 200, 200)])
def test_needed_success_is_the_first_count_whose_ci_clears_the_baseline(s_b, n_b, n):
    need = separable.needed_success(s_b, n_b, n)
    top = 1 - wilson_interval(n_b - s_b, n_b)[0]
    lows = [1 - wilson_interval(n - k, n)[1] for k in range(n + 1)]
    ok = [k for k in range(n + 1) if lows[k] > top]
    assert need == (ok[0] / n if ok else None)
    if need is not None:  # one success fewer does not clear it
        k = int(round(need * n))
        assert 1 - wilson_interval(n - (k - 1), n)[1] <= top


def test_best_path_reused_paths_once_and_closed_loop_rows_skipped(tmp_path, capsys):
    rounds = [_row("green", "planned", "a", 0.20, 200), _row("green", "planned", "a", 0.20, 200),
              _row("green", "detour", "b", 0.05, 60), _row("red", "planned", "c", 0.5, 200)]
    tasks = {"green": {"additive": _method(160), "shortest": _method(60), "rl": _method(190, path=False)},
             "red": {"additive": _method(100)}}
    green, red = separable.main(_argv(*_files(tmp_path, rounds, tasks)))
    assert green["paths_on_record"] == 4  # a, b, and the two evaluated planner paths; not the rl row
    assert green["best"] == "refine:detour:b" and green["best_success"] == pytest.approx(0.95)
    assert green["any_reaches_needed"] is (0.95 >= green["needed_success"])
    assert red["best_success"] == pytest.approx(0.5) and red["any_reaches_needed"] is False
    assert len(capsys.readouterr().out.strip().splitlines()) == 2
    lo, hi = green["baseline_ci"]
    assert lo < 0.8 < hi


def test_bad_input_names_the_problem(tmp_path):
    r, e = _files(tmp_path, [], {"green": {"shortest": _method(60)}})
    with pytest.raises(ValueError, match="no method 'additive'"):
        separable.main(_argv(r, e))
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="not a readable JSON"):
        separable.main(_argv(str(bad), e))
    r2, e2 = _files(tmp_path, [{"task": "green"}], {"green": {"additive": _method(60)}})
    with pytest.raises(ValueError, match="missing"):
        separable.main(_argv(r2, e2))


def test_several_refine_runs_pool_their_routes_once(tmp_path):
    a, e = _files(tmp_path, [_row("green", "planned", "a", 0.20, 200)], {"green": {"additive": _method(160)}})
    b = tmp_path / "rounds_b.json"
    b.write_text(json.dumps([_row("green", "rival:additive", "a", 0.10, 60), _row("green", "planned", "z", 0.02, 200)]))
    (row,) = separable.main([a, str(b), "--results", e])
    assert row["paths_on_record"] == 3  # a (once, its 200-trial row), z, the evaluated additive path
    assert row["best"] == "refine:planned:z" and row["any_reaches_needed"] is True


def test_the_script_names_bad_input_without_a_traceback(tmp_path):
    import subprocess

    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "separable.py"
    r = subprocess.run([sys.executable, str(script), str(bad), "--results", str(bad)], capture_output=True, text=True)
    assert r.returncode == 2
    assert "error:" in r.stderr and "not a readable JSON" in r.stderr and "Traceback" not in r.stderr


def test_a_task_with_no_flown_path_is_named(tmp_path):
    r, e = _files(tmp_path, [], {"green": {"additive": _method(160, path=False)}})
    with pytest.raises(ValueError, match="task 'green': no flown path on record"):
        separable.main(_argv(r, e))


def test_stop_split_counts_the_last_state_apart_and_bounds_every_route(tmp_path):
    """Failures at a path's last state are the stop's; the bound is one minus the lowest stop
    rate, and it is compared with the success a separated route would need."""
    def m(successes, failed_states, states=5):
        d = _method(successes)
        d["path"], d["failed_states"] = [[0, 0, i] for i in range(states)], failed_states
        return d

    # additive: 10 fail before the stop, 40 of the 190 reaching it fail there; shortest: 30 of 200 at the stop
    tasks = {"green": {"additive": m(150, [1] * 10 + [4] * 40), "shortest": m(170, [4] * 30),
                       "rl": _method(190, path=False)}}
    (row,) = separable.main(_argv(*_files(tmp_path, [], tasks)))
    by = {x["method"]: x for x in row["stop"]}
    assert set(by) == {"additive", "shortest"}
    assert by["additive"]["before_stop"] == pytest.approx(0.05)
    assert (by["additive"]["stop_failures"], by["additive"]["stop_reached"]) == (40, 190)
    assert by["additive"]["stop_rate"] == pytest.approx(40 / 190)
    lo, hi = by["additive"]["stop_ci"]
    assert lo < 40 / 190 < hi
    assert row["stop_bound"] == pytest.approx(1 - 30 / 200)
    need = separable.needed_success(150, 200, 200)
    assert row["needed_success"] == need and 0.85 < need  # a stop failing 0.15 leaves too little
    assert row["stop_bound_reaches_needed"] is False
    clean = {"green": {"additive": m(150, [4] * 50), "shortest": m(199, [4])}}  # a near-perfect stop seen once
    (row,) = separable.main(_argv(*_files(tmp_path, [], clean)))
    assert row["stop_bound"] == pytest.approx(0.995) and row["stop_bound_reaches_needed"] is True
    (row,) = separable.main(_argv(*_files(tmp_path, [], {"green": {"additive": m(150, [0] * 50)}})))
    assert row["stop"][0]["stop_reached"] == 150 and row["stop"][0]["stop_rate"] == 0.0
    lost = {"green": {"additive": m(0, [2] * 200)}}  # nobody reaches the stop: no rate, no bound
    (row,) = separable.main(_argv(*_files(tmp_path, [], lost)))
    assert row["stop"][0]["stop_rate"] is None and row["stop"][0]["stop_ci"] is None and row["stop_bound"] is None
    assert row["stop_bound_reaches_needed"] is None
    bad = {"green": {"additive": m(150, [1] * 10)}}  # 50 failures, 10 states listed
    with pytest.raises(ValueError, match="one state index"):
        separable.main(_argv(*_files(tmp_path, [], bad)))
    bad = {"green": {"additive": m(150, [9] * 50)}}
    with pytest.raises(ValueError, match="0..4"):
        separable.main(_argv(*_files(tmp_path, [], bad)))
    bad = {"green": {"additive": m(150, ["x"] * 50)}}
    with pytest.raises(ValueError, match="must be state indices"):
        separable.main(_argv(*_files(tmp_path, [], bad)))
