"""The planned-path criterion against a model's own noise: training.metrics.within_tolerance_null,
risk.decomposed_fit.dispersion_mle / dispersion_interval and benchmarks/planned_floor.py."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import planned_floor  # noqa: E402

from risk.decomposed_fit import dispersion_interval, dispersion_mle  # noqa: E402
from tests.test_decomposed import synthetic_model  # noqa: E402
from training.metrics import ci_gap, wilson_interval, within_tolerance_null  # noqa: E402


def _direct(r, n, phi, tol, draws, seed):
    """The same chance per path by a plain loop over ci_gap (another generator)."""
    rng = np.random.default_rng(seed)
    hits = np.zeros(len(r))
    for _ in range(draws):
        for j, (rj, nj) in enumerate(zip(r, n)):
            q = rng.beta(rj * (1 / phi - 1), (1 - rj) * (1 / phi - 1)) if phi > 0 else rj
            k = rng.binomial(nj, q)
            lo, hi = wilson_interval(k, nj)
            hits[j] += abs(ci_gap(rj, (float(lo), float(hi)))) <= tol
    return hits / draws


def test_null_agrees_with_a_plain_loop_and_orders_by_noise():
    r, n = [0.1, 0.45, 0.8], [200, 100, 60]
    got = within_tolerance_null(r, n, 0.1, 0.03, draws=6000, seed=3)
    want = _direct(r, n, 0.1, 0.03, 3000, seed=11)
    np.testing.assert_allclose(got["per_path"], want, atol=0.04)  # Monte Carlo error ~0.01
    assert got["mean"] == pytest.approx(sum(got["per_path"]), abs=1e-9)
    exact = within_tolerance_null(r, n, 0.0, 0.03, draws=6000, seed=3)
    noisy = within_tolerance_null(r, n, 0.4, 0.03, draws=6000, seed=3)
    assert noisy["mean"] < got["mean"] < exact["mean"]
    assert min(exact["per_path"]) > 0.95  # a 95% CI widened by 0.03 holds the exact rate
    assert within_tolerance_null(r, n, 0.1, 0.03, draws=6000, seed=3) == got  # seeded


def test_null_counts_and_p_value():
    # a million trials: the CI is +-0.001, so a tolerance of 0.01 always holds the exact rate ...
    big = within_tolerance_null([0.2, 0.5], [10**6, 10**6], 0.0, 0.01, observed=2, draws=200)
    assert big["p_all"] == 1.0 and big["mean"] == 2 and big["p_value"] == 1.0
    # ... and with no tolerance the 95% CI holds it about 95% of the time per path
    bare = within_tolerance_null([0.2, 0.5], [10**6, 10**6], 0.0, 0.0, draws=4000)
    assert all(0.93 < c < 0.97 for c in bare["per_path"])
    one = within_tolerance_null([0.3] * 8, [100] * 8, 0.2, 0.03, observed=0, draws=4000)
    assert 0 < one["p_value"] < 0.1 and one["p05"] <= one["median"] <= one["p95"]
    # one phi per path: a path with phi 0 keeps its exact chance beside a noisy one
    mixed = within_tolerance_null([0.3, 0.3], [200, 200], [0.0, 0.3], 0.03, draws=4000)
    assert mixed["per_path"][0] > 0.95 > mixed["per_path"][1]
    assert mixed["dispersion"] == [0.0, 0.3]


@pytest.mark.parametrize("kw, match", [
    ({"dispersion": 1.0}, "dispersion must be"), ({"dispersion": [0.1, 0.1, 0.1]}, "dispersion must be"),
    ({"tolerance": -0.01}, "tolerance must be"), ({"tolerance": float("nan")}, "tolerance must be"),
    ({"trials": [10]}, "equal-length"), ({"predicted": [0.2, 1.5]}, "probabilities"), ({"trials": [10, 0]}, "trials >= 1"),
    ({"draws": 0}, "draws must be")])
def test_null_bad_input(kw, match):
    args = {"predicted": [0.2, 0.4], "trials": [10, 20], "dispersion": 0.1, "tolerance": 0.03} | kw
    with pytest.raises(ValueError, match=match):
        within_tolerance_null(**args)


def test_dispersion_mle_finds_phi_and_its_interval_holds_it():
    rng = np.random.default_rng(5)
    r = rng.uniform(0.1, 0.8, 400)
    n = np.full(400, 50)
    phi = 0.1
    k = rng.binomial(n, rng.beta(r * (1 / phi - 1), (1 - r) * (1 / phi - 1)))
    est = dispersion_mle(k, n, r)
    lo, hi = dispersion_interval(k, n, r)
    assert 0.07 < est < 0.14 and lo < phi < hi and lo < est < hi
    kb = rng.binomial(n, r)  # binomial paths: phi ~ 0, and 0 is not excluded
    assert dispersion_mle(kb, n, r) < 0.01
    assert dispersion_interval(kb, n, r)[0] == 0.0
    wide = dispersion_interval(k[:5], n[:5], r[:5])  # five paths say little
    assert wide[1] - wide[0] > hi - lo
    for bad, match in (((np.array([60]), [50], [0.3]), "failures 0 <= k <= n"), (([1], [5], [1.2]), "probabilities"),
                       (([1, 2], [5], [0.3]), "equal-length"), (([1.5], [5], [0.3]), "integer")):
        with pytest.raises(ValueError, match=match):
            dispersion_mle(*bad)
    with pytest.raises(ValueError, match="confidence"):
        dispersion_interval(k, n, r, confidence=1.0)


def _model(tmp_path, phi, name="m.pt") -> Path:
    m = synthetic_model(seed=1, members=2)
    m.dispersion, m._mean = phi, None
    m.save(tmp_path / name)
    return tmp_path / name


def _evaluate_file(tmp_path, phi=0.05) -> Path:
    for run in ("fit", "ref"):
        (tmp_path / run).mkdir(exist_ok=True)
        _model(tmp_path / run, phi, "model.pt")
    route = [[0, 0], [0, 1], [1, 1]]

    def row(pred, ok, path, by):
        return {"trials": 200, "successes": ok, "predicted_risk": pred, "path": path, "predicted_by": by}
    tasks = {"green": {"risk_aware_learned": row(0.2, 160, route, "learned"),
                       "risk_aware_refined": row(0.2, 160, route, "refined"),  # the same route: one result
                       "shortest": row(0.7, 100, [[0, 0], [1, 1]], "refined"),  # observed 0.5: a miss
                       "rl": {"trials": 200, "successes": 0, "predicted_risk": None}}}
    f = tmp_path / "results.json"
    f.write_text(json.dumps({"tasks": tasks, "config": {"fit_run": str(tmp_path / "fit"),
                                                        "refined_run": str(tmp_path / "ref")}}))
    return f


def test_reads_evaluate_results_counts_a_route_once(tmp_path, capsys):
    (res,) = planned_floor.main([str(_evaluate_file(tmp_path)), "--draws", "2000"])
    assert (res["rows"], res["rows_within"], res["paths"], res["within"]) == (3, 2, 2, 1)
    assert [p["method"] for p in res["per_path"]] == ["risk_aware_learned", "shortest"]
    assert res["phi_model"] == [0.05] and res["null"]["paths"] == 2 and res["null"]["observed"] == 1
    assert res["null_binomial"]["mean"] > res["null"]["mean"]
    assert res["phi_paths_ci"][0] <= res["phi_paths"] <= res["phi_paths_ci"][1]
    assert res["phi_paths"] > 0.01  # 0.5 observed against 0.7 predicted at 200 trials: over-dispersed
    assert len(capsys.readouterr().out.strip().splitlines()) == 1


def test_reads_planners_mode_transfer(tmp_path):
    mf = _model(tmp_path, 0.12)
    rows = [{"task": "under", "family": f, "states": s, "predicted": p, "trials": 100, "failures": k}
            for f, s, p, k in (("risk_aware_learned", 20, 0.24, 43), ("risk_aware_pessimistic", 20, 0.24, 43),
                               ("additive", 18, 0.38, 26))]
    t = tmp_path / "transfer.json"
    t.write_text(json.dumps({"mode": "planners", "model": str(mf), "tolerance": 0.03, "per_path": rows}))
    (res,) = planned_floor.main([str(t), "--draws", "1000"])
    assert (res["rows"], res["paths"], res["within"], res["rows_within"]) == (3, 2, 1, 1)
    assert res["kind"] == "transfer" and res["phi_model"] == [0.12]
    # With the routes' cells (transfer.py since 2026-12-24) a route is told by its cells: three
    # rows alike in states, prediction and outcome (one route by the old key) on two routes
    # count two, and on three routes three.
    rows[2] |= {"states": 20, "predicted": 0.24, "failures": 43}
    for r, c in zip(rows, ([[0, 0, 0]] * 20, [[0, 0, 0]] * 20, [[1, 1, 1]] * 20)):
        r["cells"] = c
    t.write_text(json.dumps({"mode": "planners", "model": str(mf), "tolerance": 0.03, "per_path": rows}))
    assert planned_floor.main([str(t), "--draws", "100"])[0]["paths"] == 2
    rows[1]["cells"] = [[2, 2, 2]] * 20
    t.write_text(json.dumps({"mode": "planners", "model": str(mf), "tolerance": 0.03, "per_path": rows}))
    assert planned_floor.main([str(t), "--draws", "100"])[0]["paths"] == 3
    for r in rows:
        del r["cells"]
    t.write_text(json.dumps({"mode": "planners", "model": str(mf), "tolerance": 0.03, "per_path": rows}))
    assert planned_floor.main([str(t), "--draws", "100"])[0]["paths"] == 1  # the old files' key


def test_bad_files_are_one_clear_error(tmp_path):
    bad = tmp_path / "x.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="not a readable JSON results file"):
        planned_floor.main([str(bad)])
    bad.write_text(json.dumps({"per_path": []}))  # a random-path transfer.json, not the planners mode
    with pytest.raises(ValueError, match="planners-mode transfer.json"):
        planned_floor.main([str(bad)])
    bad.write_text(json.dumps({"tasks": {"green": {"rl": {"trials": 5, "successes": 0, "predicted_risk": None}}},
                               "config": {"fit_run": "a", "refined_run": "b"}}))
    with pytest.raises(ValueError, match="no planned path with a predicted risk"):
        planned_floor.main([str(bad)])
    with pytest.raises(SystemExit):
        planned_floor.main([str(_evaluate_file(tmp_path)), "--draws", "0"])
