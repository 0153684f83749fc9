"""Fitting speed of the default decomposed model on the main job's trials (issue 28: <= 60 s).

    python benchmarks/bench_decomposed_fit.py [--trials runs/trials/default] [--config configs/fit_risk.yaml]
        [--dense-steps 20]

Fits :func:`risk.decomposed_fit.fit_decomposed` with fit_risk.py's settings on the training
and validation paths of a finished collection (no trial is flown), as the main job does, and
prints one JSON line: the seconds of each step of the fit (curves, ranking, selection,
ensemble, total) against the 60 s target, the pairs chosen and the validation NLL. So that
a number from a noisy machine can be read, it also times, in the same run, one
loss-and-gradient step of the chosen model's ensemble with the fit's sparse maps and with
the dense products the fit used before 2026-12-24 (``--dense-steps`` steps each; 0 skips
it), and reports their ratio.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from risk.decomposed_fit import DecomposedFitConfig, PathSet, _Data, _spec, _Tables, fit_decomposed, path_set

TARGET_SECONDS = 60.0


def step_seconds(train: PathSet, names, pairs, cfg: DecomposedFitConfig, steps: int) -> dict[str, dict]:
    """Per layout (``sparse``: the fit's maps; ``dense``: the same maps as dense matrices),
    the seconds of one loss-and-gradient step of ``cfg.members`` tables of ``pairs`` on
    ``train`` (mean over ``steps`` >= 1) and the loss (the same in both up to rounding)."""
    spec = _spec(tuple(names), train, [(names.index(a), names.index(b)) for a, b in pairs], cfg)
    d = _Data(train, spec)
    tables = _Tables(spec, cfg.members)
    dense = [torch.from_numpy(m.toarray()) for m in d.mats]
    w = d.count[None].expand(cfg.members, -1)

    def loss(h: torch.Tensor, products) -> torch.Tensor:
        before, h_j, h_c = products(h)
        h_c = h_c.clamp(min=1e-12)
        fail_term = torch.log(-torch.expm1(-h_c)) - (h_j - h_c)
        return ((before - torch.where(d.failed[None], fail_term, torch.zeros_like(fail_term))) * w).sum()

    layouts = {"sparse": lambda h: (d.sA.apply(h), d.sJ.apply(h), d.sCm.apply(h)),
               "dense": lambda h: tuple(h @ m.T for m in dense)}
    out = {}
    for name, products in layouts.items():
        for k in range(steps + 1):  # the first step warms up
            if k == 1:
                t = time.perf_counter()
            tables.theta.grad = None
            value = loss(tables.knot_hazards(), products)
            value.backward()
        out[name] = {"seconds": (time.perf_counter() - t) / steps, "loss": float(value.detach())}
    return out


def main(argv: list[str] | None = None) -> dict:
    from training import fit_risk
    from training.shards import load_trials

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", default="runs/trials/default", help="a fit_risk.py collection folder")
    ap.add_argument("--config", default=None, help="fit_risk.py YAML (default: configs/fit_risk.yaml)")
    ap.add_argument("--dense-steps", type=int, default=20, help="steps timed per layout (0: skip)")
    a = ap.parse_args(argv)
    if a.dense_steps < 0:
        raise ValueError(f"--dense-steps must be >= 0, got {a.dense_steps}")
    cfg, _ = fit_risk.parse([] if a.config is None else ["--config", a.config])
    if cfg.model.kind != "pairs":
        raise ValueError(f"model.interaction is {cfg.model.kind!r}: this benchmark times the decomposed fit ('pairs')")
    folder = Path(a.trials)
    if not (folder / "plan.json").is_file():
        raise ValueError(f"--trials: {folder} is not a collection folder (no plan.json); run python training/fit_risk.py")
    trials, _ = load_trials(folder)
    fs = fit_risk.fit_split(cfg, trials, fit_risk.load_plans(folder), fit_risk.extra_trials(cfg))
    names = cfg.feature_names
    train, val = path_set(fs.train, fs.train_groups), path_set(fs.val, fs.val_groups)
    dcfg = cfg.model.decomposed(cfg.seed)
    fit = fit_decomposed(train, val, names, dcfg)
    out = {"trials": str(folder), "training_rows": len(train.count), "seconds": {k: round(v, 2) for k, v in fit.seconds.items()},
           "target_seconds": TARGET_SECONDS, "met": fit.seconds["total"] <= TARGET_SECONDS,
           "pairs": list(fit.model.pair_names), "val_nll": round(fit.val_nll, 4)}
    if a.dense_steps:
        threads = torch.get_num_threads()
        torch.set_num_threads(1)  # as in the fit
        try:
            st = step_seconds(train, names, fit.model.pairs, dcfg, a.dense_steps)
        finally:
            torch.set_num_threads(threads)
        out["step_ms"] = {k: round(1e3 * v["seconds"], 3) for k, v in st.items()}
        out["dense_over_sparse"] = round(st["dense"]["seconds"] / st["sparse"]["seconds"], 2)
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    from training.log import run_cli

    run_cli(main)
