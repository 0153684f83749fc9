"""Does each one-feature curve earn its place? Its validation gain and z, the pair test applied to curves.

The pair selection of :func:`risk.decomposed_fit.fit_decomposed` keeps a pair only when its
validation gain is significant over validation paths (``model.min_z``). The curves are
always fitted. This fits the curves-only model (step 1 of the fit) on the main job's
trials, then refits it once per curve with that curve held at zero, and reports the
validation NLL that curve gains and the gain's z over validation paths
(:func:`risk.decomposed_fit.path_gain`). A curve with no significant gain is fitting noise
(e.g. the bumps of the visibility curve). No trial is flown; it reads a finished
collection (seconds per curve).

    python benchmarks/curve_gain.py [--trials runs/trials/default] [--config configs/fit_risk.yaml]

One JSON line: per curve ``gain`` (nats per validation trial) and ``z``.

It uses the fit's own internals (``_spec``, ``_Tables``, ``_train``, ``_Data``,
``_path_nll``) so that the refits are the fit's step 1 exactly, with one curve masked.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from risk.decomposed_fit import (
    DecomposedFitConfig,
    PathSet,
    _Data,
    _path_nll,
    _spec,
    _Tables,
    _train,
    path_gain,
    path_set,
)


def curve_gains(train: PathSet, val: PathSet, names, cfg: DecomposedFitConfig) -> dict[str, dict]:
    """Per feature: the validation NLL gain [nats per trial] of its curve in the curves-only
    model, and the gain's z over validation paths (each refit from the same start)."""
    cfg.validate()
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        torch.manual_seed(cfg.seed)
        spec = _spec(tuple(names), train, (), cfg)
        trd, vad = _Data(train, spec), _Data(val, spec)
        ones = torch.from_numpy(train.count)[None].double()
        full = _Tables(spec, 1)
        _train(full, trd, vad, ones, cfg)
        with_all = _path_nll(full, vad)
        off = spec.offsets
        out = {}
        for k, name in enumerate(names):
            mask = np.ones((1, int(off[-1])))
            mask[0, off[k]:off[k + 1]] = 0.0
            t = _Tables(spec, 1, mask=mask)
            _train(t, trd, vad, ones, cfg)
            gain, z = path_gain(_path_nll(t, vad), with_all, val.trials)
            out[name] = {"gain": gain, "z": z}
        return out
    finally:
        torch.set_num_threads(threads)


def main(argv: list[str] | None = None) -> dict:
    from training import fit_risk
    from training.shards import load_trials

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", default="runs/trials/default", help="a fit_risk.py collection folder")
    ap.add_argument("--config", default=None, help="fit_risk.py YAML (default: configs/fit_risk.yaml)")
    a = ap.parse_args(argv)
    cfg, _ = fit_risk.parse([] if a.config is None else ["--config", a.config])
    folder = Path(a.trials)
    if not (folder / "plan.json").is_file():
        raise ValueError(f"--trials: {folder} is not a collection folder (no plan.json); run python training/fit_risk.py")
    trials, _ = load_trials(folder)
    plans = fit_risk.load_plans(folder)
    fs = fit_risk.fit_split(cfg, trials, plans, fit_risk.extra_trials(cfg))
    names = cfg.feature_names
    res = curve_gains(path_set(fs.train, fs.train_groups), path_set(fs.val, fs.val_groups), names,
                      cfg.model.decomposed(cfg.seed))
    out = {"trials": str(folder), "min_z": cfg.model.min_z, "curves": res}
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    from training.log import run_cli

    run_cli(main)
