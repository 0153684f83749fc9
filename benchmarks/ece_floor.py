"""The ECE an exactly calibrated model would show: how much of a measured ECE the design explains.

A held-out ECE over a few paths is not a property of the model alone. Trials of one path
share its features, so within a bin of predicted risk the observed rate of a handful of
paths deviates from their mean prediction by what the features cannot see, however well
the model is calibrated on average. This reads finished results (no trial is flown) and
sets the measured ECE against the distribution of the ECE of a model that is calibrated by
construction, on the same design (:func:`training.metrics.ece_null`): each path's true rate
is Beta around its prediction with the model's own path over-dispersion phi (fitted on
validation paths, stored in the model), its failures binomial. ``p_value`` is the share of
such draws at least as large as the measured ECE.

    python benchmarks/ece_floor.py runs/default/metrics.json runs/transfer/transfer.json ...
        [--design 120x50] [--draws 4000] [--seed 0]

``metrics.json`` (fit_risk.py) carries its own phi; a ``transfer.json`` names its model file,
whose phi is read from it. ``--design PxT`` adds the floor on a design of P paths of T
trials each whose predictions are drawn (seeded, with replacement) from the file's: what a
rebalanced held-out set would measure. One JSON line per file.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import numpy as np

from training.collect_trials import resolve
from training.metrics import ece_null


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", nargs="+", help="metrics.json of fit_risk.py or transfer.json of transfer.py")
    ap.add_argument("--design", action="append", default=[], help="PATHSxTRIALS, e.g. 120x50 (repeatable)")
    ap.add_argument("--draws", type=int, default=4000)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    for d in a.design:
        m = re.fullmatch(r"([1-9][0-9]{0,5})x([1-9][0-9]{0,6})", d)
        if m is None:
            ap.error(f"--design: {d!r} is not PATHSxTRIALS (positive integers, e.g. 120x50)")
    if not 1 <= a.draws <= 1_000_000:
        ap.error(f"--draws must be in 1..1000000, got {a.draws}")
    return a


def design_of(path: Path) -> dict:
    """Predicted risk and trials per held-out path, the measured ECE and the model's phi of
    one results file. Raises ValueError naming the file when it is neither kind."""
    try:
        d = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise ValueError(f"{path}: not a readable JSON results file ({type(e).__name__}: {e})") from None
    try:
        if isinstance(d, dict) and "held_out_paths" in d:  # fit_risk.py
            rows = list(d["held_out_paths"].values())
            phi = d.get("dispersion")
            observed = d["ece"]
        elif isinstance(d, dict) and "per_path" in d:  # transfer.py
            rows = d["per_path"]
            observed = d["learned"]["ece"]
            from risk.learned import load_model

            phi = getattr(load_model(resolve(d["model"])), "dispersion", None)
        else:
            raise KeyError("held_out_paths or per_path")
        r = np.array([float(x["predicted"]) for x in rows])
        n = np.array([int(x["trials"]) for x in rows])
    except (KeyError, TypeError, AttributeError) as e:
        raise ValueError(f"{path}: not a metrics.json of fit_risk.py or a transfer.json of transfer.py "
                         f"(missing {e})") from None
    return {"predicted": r, "trials": n, "ece": float(observed), "dispersion": None if phi is None else float(phi)}


def main(argv: list[str] | None = None) -> list[dict]:
    a = parse(argv)
    out = []
    for f in a.results:
        d = design_of(Path(f))
        phi = d["dispersion"]
        res = {"file": f, "paths": len(d["predicted"]), "trials": int(d["trials"].sum()), "ece": d["ece"],
               "binomial": ece_null(d["predicted"], d["trials"], 0.0, d["ece"], draws=a.draws, seed=a.seed)}
        if phi is not None:
            res["over_dispersed"] = ece_null(d["predicted"], d["trials"], phi, d["ece"], draws=a.draws, seed=a.seed)
            rng = np.random.default_rng(a.seed)
            for spec in a.design:
                p, t = (int(v) for v in spec.split("x"))
                r = rng.choice(d["predicted"], size=p, replace=True)
                res[f"design_{spec}"] = ece_null(r, np.full(p, t), phi, draws=a.draws, seed=a.seed)
        print(json.dumps(res))
        out.append(res)
    return out


if __name__ == "__main__":
    from training.log import run_cli

    run_cli(main)
