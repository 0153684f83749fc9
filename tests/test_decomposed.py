"""The decomposable learned model (issue 28): purification, pair checks, the fit, files,
shares, and planners with pair elements against brute force."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import risk
from risk.decomposed import DecomposedRisk, check_pairs, interp_weights, purify
from risk.decomposed_fit import DecomposedFitConfig, PathSet, fit_decomposed, path_gain
from risk.learned import LearnedRisk, load_model

NAMES = (*risk.FEATURE_NAMES, "stop")


def _bilinear(table, ka, kb, a, b):
    la, wa = interp_weights(a, ka)
    lb, wb = interp_weights(b, kb)
    ha, hb = np.minimum(la + 1, len(ka) - 1), np.minimum(lb + 1, len(kb) - 1)
    return (table[la, lb] * (1 - wa) * (1 - wb) + table[ha, lb] * wa * (1 - wb)
            + table[la, hb] * (1 - wa) * wb + table[ha, hb] * wa * wb)


def _lin(curve, k, x):
    lo, w = interp_weights(x, k)
    return curve[lo] * (1 - w) + curve[np.minimum(lo + 1, len(k) - 1)] * w


@given(st.integers(0, 2**31 - 1))
def test_purify_keeps_every_total_and_leaves_no_curve_part(seed):
    """The total hazard is unchanged at any point of both features (not only at knots), every
    part stays >= 0, and afterwards every row and column of the pair touches zero on the
    support: no function of one feature can come out of it."""
    rng = np.random.default_rng(seed)
    ka = np.sort(rng.choice(np.linspace(0, 3, 13), 7, replace=False))
    kb = np.sort(rng.choice(np.linspace(0, 1, 9), 5, replace=False))
    pa, pb = ka[[0, 2, 4, 6]], kb[[0, 2, 4]]
    ca, cb = rng.random((2, len(ka))), rng.random((2, len(kb)))
    pair = rng.random((2, len(pa), len(pb))) + rng.random((2, len(pa), 1))  # with a part a curve can carry
    support = rng.random((len(pa), len(pb))) < 0.8
    support[:, 0] = support[0, :] = True
    na, nb, npair = purify(ca, cb, pair, ka, kb, pa, pb)
    a, b = rng.uniform(-0.5, 3.5, 400), rng.uniform(-0.2, 1.2, 400)
    for m in range(2):
        before = _lin(ca[m], ka, a) + _lin(cb[m], kb, b) + _bilinear(pair[m], pa, pb, a, b)
        after = _lin(na[m], ka, a) + _lin(nb[m], kb, b) + _bilinear(npair[m], pa, pb, a, b)
        np.testing.assert_allclose(after, before, rtol=0, atol=1e-12)
    assert (na >= ca - 1e-15).all() and (nb >= cb - 1e-15).all() and (npair >= 0).all()
    np.testing.assert_allclose(npair.min(axis=2), 0, atol=1e-12)
    np.testing.assert_allclose(npair.min(axis=1), 0, atol=1e-12)
    # on a partial support the minima are over the supported cells
    _, _, sp = purify(ca, cb, pair, ka, kb, pa, pb, support)
    masked = np.where(support[None], sp, np.inf)
    np.testing.assert_allclose(masked.min(axis=2), 0, atol=1e-12)
    np.testing.assert_allclose(masked.min(axis=1), 0, atol=1e-12)


def test_purify_refuses_pair_knots_off_the_curve_knots():
    with pytest.raises(ValueError, match="among the curve knots"):
        purify(np.zeros((1, 3)), np.zeros((1, 2)), np.zeros((1, 2, 2)), [0, 1, 2], [0, 1], [0, 1.5], [0, 1])


@pytest.mark.parametrize("pairs, match", [
    (["distance:wind"], "unknown element 'wind'"),
    (["turn:turn"], "repeats the element 'turn'"),
    (["turn:distance", "distance:turn"], "given twice"),
    (["distance"], "not a pair element name"),
])
def test_bad_pairs_name_the_problem(pairs, match):
    with pytest.raises(ValueError, match=match):
        check_pairs(pairs, NAMES)


def test_pairs_are_put_in_feature_order():
    assert check_pairs(["stop:distance", ("turn", "visibility")], NAMES) == (("distance", "stop"),
                                                                            ("visibility", "turn"))


# -- a model with known tables -----------------------------------------------------------------
KNOTS = {
    "distance": [0.0, 0.5, 1.0, 2.0], "visibility": [0.0, 1.0], "action_length": [0.0, 1.0, 1.5],
    "turn": [0.0, 0.8, 1.6, 3.2], "tether_length": [0.0, 2.0, 6.0], "tether_contacts": [0.0, 1.0, 2.0],
    "stop": [0.0, 1.0],
}


def synthetic_model(seed=0, members=3, pairs=(("distance", "turn"), ("distance", "stop"))):
    rng = np.random.default_rng(seed)
    curves = [rng.uniform(0, 0.05, (members, len(KNOTS[n]))) for n in NAMES]
    pk = [(np.asarray(KNOTS[a]), np.asarray(KNOTS[b])) for a, b in pairs]
    tabs = [rng.uniform(0, 0.1, (members, len(a), len(b))) for a, b in pk]
    return DecomposedRisk(NAMES, [KNOTS[n] for n in NAMES], curves, pairs, pk, tabs).purified()


def test_mean_model_is_the_mean_hazard_and_intervals_bracket_members():
    m = synthetic_model(members=4)
    rows = np.random.default_rng(1).uniform(0, 2, (12, len(NAMES)))
    rows[:, -1] = 0
    rows[-1, -1] = 1
    total = m.member_hazards(rows).sum(-1).mean(0)
    np.testing.assert_allclose(m.hazards(rows).sum(-1), total, rtol=0, atol=1e-12)
    mid, lo, hi = m.interval(rows)
    risks = m.path_risks(rows)
    assert risks.min() - 1e-12 <= lo <= hi <= risks.max() + 1e-12
    assert m.member(2).members == 1
    with pytest.raises(ValueError, match="member 4 outside"):
        m.member(4)
    with pytest.raises(ValueError, match="level"):
        m.interval(rows, level=1.0)


def test_ensemble_size_below_one_and_wrong_tables_are_refused():
    with pytest.raises(ValueError, match="at least one member"):
        DecomposedRisk(NAMES, [KNOTS[n] for n in NAMES], [np.zeros((0, len(KNOTS[n]))) for n in NAMES])
    with pytest.raises(ValueError, match="members must be an int >= 1"):
        DecomposedFitConfig(members=0).validate()
    with pytest.raises(ValueError, match="hazards must be finite and >= 0"):
        DecomposedRisk(NAMES, [KNOTS[n] for n in NAMES], [-np.ones((1, len(KNOTS[n]))) for n in NAMES])


def test_model_file_round_trip_and_refusals(tmp_path):
    m = synthetic_model()
    m.config = {"run": {"name": "t"}}
    f = tmp_path / "model.pt"
    m.save(f)
    back = load_model(f)
    assert isinstance(back, DecomposedRisk) and back.pair_names == m.pair_names and back.members == m.members
    rows = np.random.default_rng(2).uniform(0, 2, (9, len(NAMES)))
    np.testing.assert_array_equal(back.risk(rows), m.risk(rows))
    assert back.config == m.config
    with pytest.raises(ValueError, match="decomposed model .*load_model"):
        LearnedRisk.load(f)
    # a changed byte of a table is caught by the checksum
    raw = bytearray(f.read_bytes())
    i = raw.find(np.asarray(m.curves[0], dtype=np.float64).tobytes()[:8])
    assert i > 0
    raw[i] ^= 0x01
    bad = tmp_path / "bad.pt"
    bad.write_bytes(bytes(raw))
    with pytest.raises(ValueError, match="checksum"):
        load_model(bad)
    # LearnedRisk files still load through the same door
    lr = LearnedRisk(hidden=4)
    lr.save(tmp_path / "lr.pt")
    assert isinstance(load_model(tmp_path / "lr.pt"), LearnedRisk)


def test_inconsistent_model_file_is_refused_naming_the_key(tmp_path):
    import torch

    from risk import model_file as mf

    m = synthetic_model()
    for key, value, match in (("pairs", [["distance", "wind"], ["distance", "stop"]], r"pairs\[0\]"),
                              ("members", 0, "members must be an int"),
                              ("knots", [[0.0, 1.0]], "one list per feature")):
        f = tmp_path / f"{key}.pt"
        m.save(f)
        blob = torch.load(f, weights_only=True)
        blob[key] = value
        blob["checksum"] = "0" * 64
        torch.save(blob, f)
        with pytest.raises(ValueError, match=match):
            mf.read_decomposed(f, DecomposedRisk)


def test_shares_sum_to_one_and_name_what_is_missing():
    m = synthetic_model()
    rows = np.random.default_rng(3).uniform(0, 2, (10, len(NAMES)))
    sh = risk.element_shares(m, [rows, rows[:4]], weights=[2, 1])
    assert set(sh) == set(m.element_names) and sum(sh.values()) == pytest.approx(1.0)
    assert 0 < risk.one_feature_share(m, sh) < 1
    with pytest.raises(ValueError, match="lack the elements"):
        risk.one_feature_share(m, {"distance": 1.0})
    assert risk.elements_of_feature(m, "distance") == ["distance", "distance:turn", "distance:stop"]
    with pytest.raises(ValueError, match="no element of feature 'wind'"):
        risk.elements_of_feature(m, "wind")
    rep = risk.RiskReport.from_table(m.risk(rows), m.element_names)
    assert sum(rep.shares.values()) == pytest.approx(1.0) and "share of -log survival" in rep.to_text()


# -- the fit on planted hazards ------------------------------------------------------------------
def planted(n_paths, trials, seed):
    """Paths of random lattice-like features; the true hazard is a distance curve, a stop
    curve and a distance:stop pair (close to a wall is risky where the UAV stops)."""
    rng = np.random.default_rng(seed)
    length = 8
    feats = np.zeros((n_paths, length, len(NAMES)))
    feats[:, :, 0] = rng.choice([0.25, 0.5, 0.75, 1.0], (n_paths, length))
    feats[:, :, 1] = rng.choice([0.0, 0.5, 1.0], (n_paths, length))
    feats[:, :, 2] = rng.choice([0.25, 0.35], (n_paths, length))
    feats[:, :, 3] = rng.choice([0.0, 0.8, 1.6], (n_paths, length))
    feats[:, :, 4] = rng.uniform(0.3, 3.0, (n_paths, length))
    feats[:, :, 5] = rng.choice([0, 1], (n_paths, length), p=[0.8, 0.2])
    feats[:, -1, 6] = 1.0
    h = (0.02 * (feats[..., 0] < 0.4) + 0.05 * feats[..., 6]
         + 1.2 * (feats[..., 0] < 0.6) * feats[..., 6])
    rows: dict[tuple, float] = {}
    for p in range(n_paths):
        surv = np.exp(-h[p])
        for _ in range(trials):
            fail = np.flatnonzero(rng.random(length) > surv)
            j = int(fail[0]) if len(fail) else -1
            rows[(p, j)] = rows.get((p, j), 0.0) + 1
    keys = sorted(rows)
    return PathSet(feats, np.full(n_paths, length), np.array([k[0] for k in keys]), np.array([k[1] for k in keys]),
                   np.ones((len(keys), len(NAMES)), dtype=bool), np.array([rows[k] for k in keys]),
                   np.arange(n_paths)), h


def test_fit_finds_the_planted_pair_and_its_risk():
    train, _ = planted(300, 6, 0)
    val, _ = planted(100, 6, 1)
    test, h = planted(50, 1, 2)
    fit = fit_decomposed(train, val, NAMES, DecomposedFitConfig(members=4, max_pairs=2, max_steps=800))
    assert fit.ranking[0]["pair"] == "distance:stop"
    assert fit.model.pair_names[0] == "distance:stop" and fit.selection[0]["kept"]
    assert fit.val_nll < fit.curves_val_nll - 0.05
    pred = np.array([-np.expm1(-fit.model.hazards(test.feats[p]).sum()) for p in range(50)])
    true = -np.expm1(-h.sum(1))
    assert np.abs(pred - true).mean() < 0.05
    # the stop-at-a-wall risk is in the pair, not spread over the distance curve
    sh = risk.element_shares(fit.model, [test.feats[p] for p in range(50)])
    assert sh["distance:stop"] > sh["distance"]
    # same seed, same tables
    again = fit_decomposed(train, val, NAMES, DecomposedFitConfig(members=4, max_pairs=2, max_steps=800))
    for a, b in zip(fit.model.curves, again.model.curves):
        np.testing.assert_array_equal(a, b)


def test_path_gain_is_the_per_trial_gain_over_its_path_standard_error():
    before = np.array([10.0, 12.0, 9.0, 11.0])
    after = np.array([9.0, 10.0, 9.5, 9.0])
    gain, z = path_gain(before, after, trials=20)
    d = before - after
    assert gain == pytest.approx(d.sum() / 20)
    assert z == pytest.approx(d.mean() / (d.std(ddof=1) / np.sqrt(len(d))))
    assert path_gain(before, before, 20) == (0.0, 0.0)
    assert path_gain(before, before - 1, 20)[1] == np.inf  # the same gain on every path
    assert path_gain(before, before + 1, 20)[1] == -np.inf


def test_min_z_keeps_only_pairs_whose_gain_stands_out_of_the_path_noise():
    train, _ = planted(300, 6, 0)
    val, _ = planted(100, 6, 1)
    cfg = DecomposedFitConfig(members=1, max_pairs=3, max_steps=600, min_z=1.645)
    fit = fit_decomposed(train, val, NAMES, cfg)
    assert fit.model.pair_names[0] == "distance:stop"
    for s in fit.selection:
        assert s["kept"] == (s["gain"] >= cfg.min_gain and s["z"] >= cfg.min_z)
    assert fit.selection[0]["z"] > 3  # the planted pair is far out of the noise
    none = fit_decomposed(train, val, NAMES, DecomposedFitConfig(members=1, max_pairs=3, max_steps=600, min_z=1e6))
    assert none.model.pair_names == () and not any(s["kept"] for s in none.selection)


def test_sparse_products_match_the_dense_product_and_its_gradient():
    import torch

    from risk.decomposed_fit import _Sparse

    rng = np.random.default_rng(3)
    w = rng.random((40, 25)) * (rng.random((40, 25)) < 0.1)
    w[7] = 0.0  # an empty row
    m = _Sparse(w)
    h = torch.from_numpy(rng.random((5, 25))).requires_grad_()
    g = torch.from_numpy(rng.random((5, 40)))
    out = m.apply(h)
    (out * g).sum().backward()
    np.testing.assert_allclose(out.detach().numpy(), h.detach().numpy() @ w.T, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(h.grad.numpy(), g.numpy() @ w, rtol=1e-13, atol=1e-15)
    # a member's products do not depend on the others batched with it
    one = m.apply(h.detach()[2:3])
    assert torch.equal(one[0], out.detach()[2])


def test_ranking_batch_scores_each_candidate_as_if_it_were_fitted_alone():
    from dataclasses import replace

    from risk.decomposed_fit import _Data, _init, _rank, _spec

    train, _ = planted(120, 6, 0)
    val, _ = planted(60, 6, 1)
    cfg = DecomposedFitConfig(rank_steps=60, min_steps=0, patience=10_000)  # no early stop: same steps
    rc = replace(cfg, pair_knots=cfg.rank_knots)
    cands = [(0, 6), (0, 3), (3, 6), (1, 2)]
    spec = _spec(NAMES, train, cands, rc)
    start = _init(spec, {})
    together = _rank(spec, start, _Data(train, spec), _Data(val, spec), cfg)
    for i, c in enumerate(cands):
        one = _spec(NAMES, train, [c], rc)
        alone = _rank(one, _init(one, {}), _Data(train, one), _Data(val, one), cfg)
        assert alone[0] == pytest.approx(together[i], rel=1e-12)
    assert together[0] < together[3]  # the planted distance x stop beats an empty pair


@pytest.mark.parametrize("value", [-1.0, float("inf"), float("nan"), "2"])
def test_bad_min_z_is_refused_naming_the_key(value):
    with pytest.raises(ValueError, match="model.min_z"):
        DecomposedFitConfig(min_z=value).validate()


# -- planners with pair elements ---------------------------------------------------------------
def test_pair_elements_keep_the_exact_planner_exact():
    """A 2-D grid, the model's elements (curves, stop, two pair elements read as joint
    elements): the exact planner's risk is the brute-force minimum over simple paths."""
    from planners import ExactTetherPlanner
    from tests.test_planners import brute_min, check_plan

    m = synthetic_model(seed=4, members=2)
    rng = np.random.default_rng(5)
    for _ in range(4):
        occ = rng.random((3, 4)) < 0.25
        occ[0, 0] = occ[2, 3] = False
        grid = risk.OccupancyGrid(occ)
        ctx = risk.FeatureContext(grid, anchor=(0.0, 0.0))
        els = m.elements(ctx, goal=(2, 3))
        assert [e.name for e in els] == list(m.element_names)
        best = brute_min(grid, els, (0, 0), (2, 3), 4)
        if best is None:
            continue
        plan = ExactTetherPlanner(grid, els, 4).plan((0, 0), (2, 3))
        check_plan(plan, grid, els, (0, 0), (2, 3))
        assert plan.risk == pytest.approx(best, abs=1e-12)


def test_dispersion_is_zero_for_binomial_paths_and_found_when_paths_scatter(tmp_path):
    """Paths whose true rate equals the model's give phi ~ 0; paths whose true rate scatters
    around it (a feature the model does not see) give phi > 0, and the path interval widens
    by it while staying around the members' risk."""
    from risk.decomposed_fit import fit_dispersion

    m = synthetic_model(members=2)
    rng = np.random.default_rng(7)
    n_paths, trials = 200, 40
    feats = rng.uniform(0, 2, (n_paths, 6, len(NAMES)))
    feats[:, :, -1] = 0
    feats[:, -1, -1] = 1
    r = np.array([-np.expm1(-m.hazards(f).sum()) for f in feats])

    def paths(rates):
        k = rng.binomial(trials, rates)
        return PathSet(feats, np.full(n_paths, 6), np.repeat(np.arange(n_paths), 2),
                       np.tile([-1, 5], n_paths), np.ones((2 * n_paths, len(NAMES)), dtype=bool),
                       np.column_stack([trials - k, k]).ravel().astype(float), np.arange(n_paths))

    assert fit_dispersion(m, paths(r)) < 0.01
    scattered = rng.beta(r * 4, (1 - r) * 4)  # phi = 1 / 5
    phi = fit_dispersion(m, paths(scattered))
    assert 0.12 < phi < 0.3
    m.dispersion, m._mean = phi, None
    _, lo, hi = m.interval(feats[0])
    _, lo0, hi0 = m.interval(feats[0], dispersion=False)
    assert lo < lo0 <= hi0 < hi
    m.save(tmp_path / "m.pt")
    assert load_model(tmp_path / "m.pt").dispersion == phi
    with pytest.raises(ValueError, match="dispersion must be"):
        DecomposedRisk(NAMES, [KNOTS[n] for n in NAMES], m.curves, dispersion=1.0)


def test_column_aware_tabulation_plans_the_same_as_reading_every_column():
    """The exact planner tabulates a pair that reads no tether column once, and one that
    ignores the move once per cell; the plan and its risk equal those of the same elements
    declared as reading every column."""
    from planners import ExactTetherPlanner

    m = synthetic_model(seed=6, members=2, pairs=(("distance", "turn"), ("distance", "stop"),
                                                  ("distance", "tether_length")))
    rng = np.random.default_rng(8)
    occ = rng.random((6, 6)) < 0.2
    occ[0, 0] = occ[5, 5] = False
    grid = risk.OccupancyGrid(occ)
    ctx = risk.FeatureContext(grid, anchor=(0.0, 0.0))
    els = m.elements(ctx, goal=(5, 5))
    assert [e.columns for e in els[len(NAMES):]] == [(0, 3), (0, 6), (0, 4)]
    every = els[:len(NAMES)] + [risk.JointFeatureElement(ctx, e.fn, name=e.name, goal=(5, 5)) for e in els[len(NAMES):]]
    a = ExactTetherPlanner(grid, els).plan((0, 0), (5, 5))
    b = ExactTetherPlanner(grid, every).plan((0, 0), (5, 5))
    assert a.risk == b.risk and np.array_equal(a.path, b.path)
    with pytest.raises(ValueError, match="columns must lie in 0..6"):
        risk.JointFeatureElement(ctx, els[-1].fn, goal=(5, 5), columns=(0, 9))
