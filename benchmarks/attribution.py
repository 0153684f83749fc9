"""Attribution checked by intervention: does the model put a factor's risk on that factor?

The ablation's path families (``benchmarks/failure_profile.py``: each holds everything but
one factor fixed) are scored by a fitted model, level by level, and set against what the
simulator did with every channel on. Per family: the observed failure rate per level with
its 95% Wilson CI, the predicted risk per level, and the share of the predicted change from
the family's first level to its last (in -log survival, where the elements add) carried by
the varied element and the pair elements that read it. The simulator knows which factor
really changed; a model that decomposes honestly puts the change there.

The observed rates are reused from ``runs/ablation/ablation.json`` (its ``all_on`` setting,
``python benchmarks/ablation.py``) when it is there, or flown now with ``--trials N``.

    python benchmarks/attribution.py [--model runs/default/model.pt] [--ablation runs/ablation/ablation.json]
        [--trials N] [--workers 2] [--out runs/attribution]

Prints one JSON line (also ``attribution.json``) and writes ``attribution.png``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import failure_profile as fp  # noqa: E402

import risk  # noqa: E402
from risk.learned import load_model  # noqa: E402
from training.atomic import prepare_out, write_text  # noqa: E402
from training.collect_trials import resolve  # noqa: E402

FAMILY_FEATURE = {"distance": "distance", "turn": "turn", "action_length": "action_length",
                  "tether_length": "tether_length", "contacts": "tether_contacts", "visibility": "visibility"}
"""The ablation's one-factor families and the feature each varies."""
TOLERANCE = 0.03
"""A level's prediction counts as right inside the observed 95% CI or within this of it."""
SHARE_TARGET = 0.6
"""Share of a family's predicted change its varied element (and its pairs) should carry."""


def parse(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="runs/default/model.pt")
    ap.add_argument("--ablation", default="runs/ablation/ablation.json",
                    help="reuse the observed rates of this ablation run (its all_on setting)")
    ap.add_argument("--trials", type=int, default=0, help="fly the families this many times instead (0: reuse)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="runs/attribution")
    a = ap.parse_args(argv)
    if a.trials < 0 or a.workers < 1:
        raise ValueError(f"--trials must be >= 0 and --workers >= 1, got {a.trials} and {a.workers}")
    return a


def observed(a: argparse.Namespace) -> tuple[dict, str]:
    """Per family and level ``{"rate", "ci95", "trials"}``, and where they come from."""
    if a.trials:
        return fp.main(a.trials, a.workers, viewpoint_trials=0, quiet=True, only=list(FAMILY_FEATURE)), "flown"
    f = resolve(a.ablation)
    if not f.is_file():
        raise ValueError(f"--ablation {f} does not exist: run python benchmarks/ablation.py, or pass --trials N")
    try:
        prof = json.loads(f.read_text())["settings"]["all_on"]["profile"]
    except (json.JSONDecodeError, KeyError, TypeError) as e:
        raise ValueError(f"--ablation {f} is not an ablation result (no settings.all_on.profile): {e}") from None
    return prof, str(f)


def score_family(model, ctx, levels: list[tuple[str, list]], feature: str, obs: dict) -> dict:
    """One family's levels: observed and predicted, and the varied element's share of the
    predicted change (see the module docstring)."""
    mine = risk.elements_of_feature(model, feature)
    rows, hazards = [], []
    for label, cells in levels:
        tab = np.asarray(model.risk(model.rows(ctx, cells)), dtype=float)
        h = -np.log1p(-np.clip(tab, 0, 1 - 1e-12)).sum(0)  # per element, over the path
        hazards.append(h)
        o = obs.get(label)
        if o is None:
            raise ValueError(f"the observed rates have no level {label!r} of the {feature!r} family")
        pred = float(-np.expm1(-h.sum()))
        lo, hi = o["ci95"]
        gap = 0.0 if lo <= pred <= hi else min(abs(pred - lo), abs(pred - hi))
        rows.append({"level": label, "observed": o["rate"], "ci95": [lo, hi], "trials": o["trials"],
                     "predicted": pred, "right": gap <= TOLERANCE})
    d = hazards[-1] - hazards[0]
    total = float(d.sum())
    cols = [model.element_names.index(e) for e in mine]
    share = float(d[cols].sum() / total) if abs(total) > 1e-9 else None
    rates = [r["observed"] for r in rows]
    hi_i, lo_i = int(np.argmax(rates)), int(np.argmin(rates))
    separated = rows[hi_i]["ci95"][0] > rows[lo_i]["ci95"][1]
    return {"feature": feature, "elements": mine, "levels": rows, "predicted_change": total,
            "share_of_change": share, "observed_effect": separated,
            "meets_share": (share is not None and share >= SHARE_TARGET) if separated else None}


def figure(path: Path, fams: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(fams)
    fig, axes = plt.subplots(1, n, figsize=(3.2 * n, 3.2), squeeze=False)
    for ax, (name, f) in zip(axes[0], fams.items()):
        x = np.arange(len(f["levels"]))
        o = np.array([r["observed"] for r in f["levels"]])
        ci = np.array([r["ci95"] for r in f["levels"]])
        ax.errorbar(x, o, yerr=[o - ci[:, 0], ci[:, 1] - o], fmt="ko", capsize=3, label="observed (95% CI)")
        ax.plot(x, [r["predicted"] for r in f["levels"]], "s-", label="predicted")
        ax.set_xticks(x, [r["level"] for r in f["levels"]], fontsize=7)
        s = f["share_of_change"]
        ax.set_title(f"{name}: share {s:.2f}" if s is not None else name, fontsize=9)
        ax.set_ylim(0, 1)
    axes[0, 0].legend(fontsize=7)
    axes[0, 0].set_ylabel("failure rate / path risk")
    fig.tight_layout()
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)


def main(argv=None) -> dict:
    a = parse(argv)
    model = load_model(resolve(a.model))
    cfg = fp.profile_config()
    from envs.scene import Scene

    scene = Scene(cfg)
    ctx = scene.feature_context
    fams_paths = fp.families(scene)
    obs, source = observed(a)
    out = prepare_out(resolve(a.out))
    fams = {name: score_family(model, ctx, fams_paths[name], feat, obs[name]) for name, feat in FAMILY_FEATURE.items()}
    effect = [f for f in fams.values() if f["observed_effect"]]
    levels = [r for f in fams.values() for r in f["levels"]]
    result = {"model": str(resolve(a.model)), "observed_from": source, "families": fams,
              "families_with_effect": [k for k, f in fams.items() if f["observed_effect"]],
              "effect_families_meeting_share": sum(bool(f["meets_share"]) for f in effect),
              "levels_right": sum(r["right"] for r in levels), "levels": len(levels),
              "share_target": SHARE_TARGET, "tolerance": TOLERANCE}
    line = json.dumps(result)
    write_text(out / "attribution.json", line + "\n")
    figure(out / "attribution.png", fams)
    print(line)
    return result


if __name__ == "__main__":
    from training.log import run_cli

    run_cli(main, (ValueError, RuntimeError))
