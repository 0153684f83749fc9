"""LearnedRisk: the likelihood by hand, recovery of known curves, persistence, bad input."""

import math

import numpy as np
import pytest
import torch

from risk import DEFAULT_CURVES, FEATURE_NAMES, FeatureContext, OccupancyGrid
from risk.learned import LearnedRisk, TrialBatch, fit_learned_risk, trial_log_likelihood


def test_likelihood_against_hand_computation():
    # two elements, three states; r given directly as log(1 - r)
    r = np.array([[[0.1, 0.2], [0.3, 0.05], [0.2, 0.4]]] * 3)
    log_surv = torch.log1p(-torch.tensor(r))
    feats = [np.zeros((3, 2))] * 3
    batch = TrialBatch.from_trials(feats, [None, 1, 2], causes=[None, None, [1]], n_features=2)
    ll = trial_log_likelihood(log_surv, batch).numpy()
    s = lambda i: (1 - r[0, i, 0]) * (1 - r[0, i, 1])  # noqa: E731
    success = s(0) * s(1) * s(2)
    fail1 = s(0) * (1 - s(1))                            # generic cause at state 1
    fail2 = s(0) * s(1) * r[0, 2, 1] * (1 - r[0, 2, 0])  # element 1 caused it, element 0 did not
    np.testing.assert_allclose(ll, np.log([success, fail1, fail2]), rtol=1e-10)


def _simulate(n_trials, seed, curves):
    rng = np.random.default_rng(seed)
    feats, fails, causes = [], [], []
    for _ in range(n_trials):
        n = int(rng.integers(3, 12))
        f = np.column_stack(
            [
                rng.uniform(0.2, 2.5, n),      # distance
                rng.uniform(0, 1, n),          # visibility
                rng.uniform(0, 2.0, n),        # action length
                rng.uniform(0, np.pi, n),      # turn
                np.linspace(0, rng.uniform(2, 25), n),
                rng.integers(0, 3, n).astype(float),
            ]
        )
        r = np.column_stack([curves[k](f[:, i]) for i, k in enumerate(FEATURE_NAMES)])
        fail = rng.random(r.shape) < r
        hit = np.flatnonzero(fail.any(axis=1))
        if len(hit):
            j = int(hit[0])
            feats.append(f)
            fails.append(j)
            # the elements that failed there; with one, the cause-specific term is exact
            causes.append([int(k) for k in np.flatnonzero(fail[j])])
        else:
            feats.append(f)
            fails.append(None)
            causes.append(None)
    return TrialBatch.from_trials(feats, fails, causes)


@pytest.mark.parametrize("mode,tol", [("generic", 0.04), ("cause", 0.06)])
def test_recovers_known_curves(mode, tol):
    """Trials drawn from known r_k (independent failures per element, Eq. 1-3) give back
    those r_k. "generic": the failure's cause is unknown, the likelihood is exact.
    "cause": the cause is the set of elements that failed at that state; the
    cause-specific term is exact for one failing element and slightly biased (low) when
    several fail at once, which these high-risk synthetic curves make common."""
    truth = DEFAULT_CURVES
    train = _simulate(8000, 0, truth)
    val = _simulate(2000, 1, truth)
    if mode == "generic":
        train.cause[:] = True
        val.cause[:] = True
    res = fit_learned_risk(train, val, seed=0)
    grids = {
        "distance": np.linspace(0.3, 2.4, 30),
        "visibility": np.linspace(0.05, 0.95, 30),
        "action_length": np.linspace(0.1, 1.9, 30),
        "turn": np.linspace(0.1, 3.0, 30),
        "tether_length": np.linspace(3, 15, 30),  # longer tethers are rare in the data
        "tether_contacts": np.array([0.0, 1.0, 2.0]),
    }
    for name, x in grids.items():
        err = np.abs(res.model.curve(name)(x) - truth[name](x)).max()
        assert err < tol, (name, err)
    # the fitted model explains held-out data about as well as the truth does
    r_true = np.stack([truth[k](val.features[..., i].numpy()) for i, k in enumerate(FEATURE_NAMES)], -1)
    truth_nll = -trial_log_likelihood(torch.log1p(-torch.tensor(r_true)), val).mean()
    assert res.val_nll < float(truth_nll) + 0.01


def test_fit_is_deterministic():
    a = _simulate(400, 3, DEFAULT_CURVES)
    b = _simulate(100, 4, DEFAULT_CURVES)
    r1 = fit_learned_risk(a, b, max_epochs=5, seed=7)
    r2 = fit_learned_risk(a, b, max_epochs=5, seed=7)
    assert r1.val_nll == r2.val_nll
    x = np.linspace(0, 3, 7)
    np.testing.assert_array_equal(r1.model.curve("turn")(x), r2.model.curve("turn")(x))


def test_save_load_and_elements(tmp_path):
    m = LearnedRisk(config={"scene_hash": "abc"})
    f = tmp_path / "model.pt"
    m.save(f)
    m2 = LearnedRisk.load(f, expect={"scene_hash": "abc"})
    x = np.linspace(0, 2, 5)
    np.testing.assert_array_equal(m.curve("distance")(x), m2.curve("distance")(x))
    with pytest.raises(ValueError, match="scene_hash"):
        LearnedRisk.load(f, expect={"scene_hash": "xyz"})
    g = OccupancyGrid(np.zeros((5, 5), bool))
    els = m2.elements(FeatureContext(g))
    assert [e.name for e in els] == list(FEATURE_NAMES)
    v = els[0](np.array([[2, 2]]))
    assert 0 < v < 1 and math.isfinite(v)
    assert els[0].cell_risk().shape == (5, 5)


def test_bad_inputs(tmp_path):
    with pytest.raises(ValueError, match="empty"):
        TrialBatch.from_trials([], [])
    with pytest.raises(ValueError, match="trial 0: features must have shape"):
        TrialBatch.from_trials([np.zeros((3, 2))], [None])
    with pytest.raises(ValueError, match="failing state 5"):
        TrialBatch.from_trials([np.zeros((3, 6))], [5])
    with pytest.raises(ValueError, match="NaN"):
        TrialBatch.from_trials([np.full((3, 6), np.nan)], [None])
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a model")
    with pytest.raises(ValueError, match="corrupt"):
        LearnedRisk.load(bad)
    with pytest.raises(ValueError, match="does not exist"):
        LearnedRisk.load(tmp_path / "none.pt")


def _fixed_interaction(r_joint: float) -> LearnedRisk:
    """Six heads at r ~ 1e-13 and an interaction head at exactly ``r_joint`` everywhere."""
    m = LearnedRisk(interaction=True)
    with torch.no_grad():
        m.heads.b3.fill_(-30.0)
        m.heads.w3.zero_()
        m.joint[-1].weight.zero_()
        m.joint[-1].bias.fill_(math.log(r_joint / (1 - r_joint)))
    return m


def test_interaction_likelihood_by_hand():
    """The interaction element is one more factor of Eq. 3 and is in every cause set: a
    failure charged to tether contacts alone may be the interaction's."""
    m = _fixed_interaction(0.2)
    assert m.element_names == (*FEATURE_NAMES, "interaction")
    b = TrialBatch.from_trials([np.zeros((3, 6))] * 2, [None, 2], [None, [FEATURE_NAMES.index("tether_contacts")]])
    np.testing.assert_allclose(m.path_risk(b).detach().numpy(), [1 - 0.8**3] * 2, rtol=1e-6)
    want = -(math.log(0.8**3) + math.log(0.8**2 * 0.2)) / 2
    assert float(m.nll(b).detach()) == pytest.approx(want, rel=1e-5)
    assert m.risk(np.zeros((4, 6))).shape == (4, 7)
    # without the interaction the same failure is the contact head's: ~ -log(1e-13), huge
    plain = LearnedRisk()
    with torch.no_grad():
        plain.heads.b3.fill_(-30.0)
        plain.heads.w3.zero_()
    assert float(plain.nll(b).detach()) > 10


def test_interaction_save_load_elements_and_fit(tmp_path):
    m = _fixed_interaction(0.05)
    f = tmp_path / "m.pt"
    m.save(f)
    m2 = LearnedRisk.load(f)
    assert m2.interaction and m2.element_names[-1] == "interaction"
    g = OccupancyGrid(np.zeros((5, 5), bool))
    els = m2.elements(FeatureContext(g))
    assert [e.name for e in els] == list(m2.element_names)
    path = np.array([[0, 0], [1, 1], [2, 1], [3, 2]])
    from risk import path_features, risk_table

    table = risk_table(path, els)  # every element evaluated on the history, the interaction too
    np.testing.assert_allclose(table, m2.risk(path_features(els[0].ctx, path)), rtol=1e-6, atol=1e-9)
    assert table[:, -1] == pytest.approx(0.05, rel=1e-6)
    with pytest.raises(ValueError, match="interaction head needs the six features"):
        LearnedRisk(("distance", "turn"), interaction=True)
    with pytest.raises(ValueError, match="no interaction head"):
        LearnedRisk().joint_risk(np.zeros((1, 6)))
    # the fit trains the joint head: it moves off its start
    a, b = _simulate(300, 5, DEFAULT_CURVES), _simulate(80, 6, DEFAULT_CURVES)
    res = fit_learned_risk(a, b, max_epochs=5, seed=0, interaction=True)
    start = LearnedRisk(interaction=True).joint[-1].bias.item()
    assert res.model.interaction and res.model.joint[-1].bias.item() != start


def test_reads_format_2_files(tmp_path):
    """Files written before the interaction head (format 2) still load on request
    (``allow_unchecked=True``: they have no checksum), without it."""
    m = LearnedRisk()
    f = tmp_path / "old.pt"
    torch.save({"format": 2, "feature_names": list(FEATURE_NAMES), "hidden": 16, "state_dict": m.state_dict(),
                "config": {}}, f)
    with pytest.warns(UserWarning, match="format 2, which has no checksum"):
        m2 = LearnedRisk.load(f, allow_unchecked=True)
    assert not m2.interaction and m2.element_names == FEATURE_NAMES
    x = np.linspace(0, 2, 5)
    np.testing.assert_array_equal(m.curve("turn")(x), m2.curve("turn")(x))
