"""What one step of the decomposed fit costs with dense and with sparse table products.

Each Adam step of the decomposed fit (``risk/decomposed_fit.py``) multiplies the knot
hazards of every ensemble member by the rows' interpolation weights (``_Data.mats``: A, J,
Cm), which are mostly zeros. This builds those matrices for the main job's training trials
and the default model's pairs, and times one loss-and-gradient step of an 8-member table set
with the products dense (the fit before 2026-12-24, 48-64 s a fit on a 2-core machine), with
torch's own CSR and COO sparse tensors (whose backward transposes the matrix at every call),
and with the fit's own map (``_Sparse``: CSR of the matrix and of its transpose, so that
the backward product is sparse too), single threaded as in the fit. It fits nothing.

    python studies/fit_step_cost.py [--trials runs/trials/default] [--model runs/default/model.pt]
        [--steps 20]

One JSON line: the matrices' shape and density, seconds per step per layout (``fit`` is the
fit's own) and the loss (the same in every layout up to rounding).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from risk.decomposed_fit import _Data, _Sparse, _spec, _Tables, path_set
from risk.learned import load_model
from training import config as C
from training.collect_trials import resolve
from training.fit_risk import FitConfig, input_rows, load_plans, split_trials, trial_batch
from training.shards import load_trials


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", default="runs/trials/default")
    ap.add_argument("--model", default="runs/default/model.pt")
    ap.add_argument("--steps", type=int, default=20)
    a = ap.parse_args(argv)
    if a.steps < 1:
        ap.error(f"--steps must be >= 1, got {a.steps}")
    torch.set_num_threads(1)
    cfg = C.load_section(FitConfig, resolve("configs/fit_risk.yaml"), "fit", {})
    folder = resolve(a.trials)
    trials, _ = load_trials(folder)
    is_train, _, _ = split_trials(trials, load_plans(folder), cfg.seed, cfg.model.val_fraction)
    names = cfg.feature_names
    ps = path_set(trial_batch(trials.select(is_train), cfg.element_causes(), names, input_rows(names, cfg.scene_context())),
                  trials.path_id[is_train])
    model = load_model(resolve(a.model))
    spec = _spec(names, ps, [(names.index(p), names.index(q)) for p, q in model.pairs], cfg.model.decomposed(cfg.seed))
    d = _Data(ps, spec)
    tables = _Tables(spec, cfg.model.members)
    w = d.count[None].expand(cfg.model.members, -1)

    def step(a_m, j_m, c_m) -> float:
        h = tables.knot_hazards()
        if isinstance(a_m, _Sparse):
            before, h_j, h_c = a_m.apply(h), j_m.apply(h), c_m.apply(h).clamp(min=1e-12)
        else:
            before, h_j = (a_m @ h.T).T, (j_m @ h.T).T
            h_c = (c_m @ h.T).T.clamp(min=1e-12)
        fail_term = torch.log(-torch.expm1(-h_c)) - (h_j - h_c)
        loss = ((before - torch.where(d.failed[None], fail_term, torch.zeros_like(fail_term))) * w).sum()
        tables.theta.grad = None
        loss.backward()
        return float(loss.detach())

    dense = [torch.from_numpy(m.toarray()) for m in d.mats]
    out = {"rows": int(dense[0].shape[0]), "knots": int(dense[0].shape[1]),
           "density": {k: float(m.nnz / (m.shape[0] * m.shape[1])) for k, m in zip(("A", "J", "Cm"), d.mats)}}
    layouts = {"dense": lambda i: dense[i], "csr": lambda i: dense[i].to_sparse_csr(),
               "coo": lambda i: dense[i].to_sparse(), "fit": lambda i: _Sparse(d.mats[i])}
    for name, conv in layouts.items():
        mats = tuple(conv(i) for i in range(3))
        step(*mats)
        t = time.perf_counter()
        for _ in range(a.steps):
            loss = step(*mats)
        out[name] = {"seconds_per_step": (time.perf_counter() - t) / a.steps, "loss": loss}
    return out


if __name__ == "__main__":
    import sys
    import warnings

    warnings.filterwarnings("ignore", message="Sparse CSR tensor support is in beta")
    try:
        print(json.dumps(main()))
    except ValueError as e:
        sys.exit(f"error: {e}")
