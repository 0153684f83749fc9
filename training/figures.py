"""Figures of fit_risk: reliability diagram, learned curves, viewpoint risk reports."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import risk  # noqa: E402
from risk.features import EXTRA_UNITS  # noqa: E402
from training import atomic  # noqa: E402

__all__ = ["reliability", "curves", "viewpoints", "eval_paths", "eval_failures", "eval_state_hazards", "learning_curve", "loss_curves"]

# units of the axes: the paper's six and the extra features
_UNITS = {**risk.FEATURE_UNITS, **EXTRA_UNITS}


def _save(fig, path: Path) -> None:
    """Save and close ``fig`` atomically (``.<stem>.tmp.png``, then renamed); a failed write
    leaves no temporary file and raises OutDirError naming ``path``."""
    try:
        with atomic.replacing(path) as tmp:
            fig.savefig(tmp, dpi=120, bbox_inches="tight")
    finally:
        plt.close(fig)


def reliability(path: Path, paths: dict[int, dict]) -> None:
    """Predicted path risk vs observed failure rate per held-out path, Wilson 95% CIs."""
    fig, ax = plt.subplots(figsize=(5, 5))
    p = np.array([d["predicted"] for d in paths.values()])
    o = np.array([d["observed"] for d in paths.values()])
    lo = np.array([d["ci_low"] for d in paths.values()])
    hi = np.array([d["ci_high"] for d in paths.values()])
    ax.plot([0, 1], [0, 1], "k--", lw=1, label="perfect calibration")
    ax.errorbar(p, o, yerr=[o - lo, hi - o], fmt="o", ms=4, capsize=2, label="held-out path (95% CI)")
    ax.set_xlabel("predicted path risk (Eq. 3, learned r_k)")
    ax.set_ylabel("observed failure rate")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.legend(loc="upper left")
    ax.set_title("Reliability on held-out paths")
    _save(fig, path)


def loss_curves(path: Path, histories: dict[str, list[dict]]) -> None:
    """Per-epoch training and validation NLL of each fitted model (``history.json``)."""
    fig, ax = plt.subplots(figsize=(6, 4))
    for (name, rows), colour in zip(histories.items(), ("C0", "C1", "C2", "C3")):
        ep = [r["epoch"] for r in rows]
        ax.plot(ep, [r["train_nll"] for r in rows], "-", color=colour, label=f"{name}: train")
        ax.plot(ep, [r["val_nll"] for r in rows], "--", color=colour, label=f"{name}: validation")
    ax.set_xlabel("epoch")
    ax.set_ylabel("NLL per trial")
    ax.set_title("fit_risk: loss curves (early stopping on validation)")
    ax.legend(fontsize=8)
    _save(fig, path)


def curves(path: Path, model, batch) -> None:
    """Each learned curve r_k against its feature, with the hand-set default, the training
    states' histogram and (ensemble models) the members' 90% band; each pair element
    ``j:k`` as a heat map of r over its two features (hatched: no training state there)."""
    names = model.feature_names
    pairs = tuple(getattr(model, "pair_names", ()))
    f = batch.features[batch.full_mask].numpy()
    n = len(names) + len(pairs)
    cols = 4
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3.3 * rows), squeeze=False)
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    members = [model.member(i) for i in range(model.members)] if getattr(model, "members", 1) > 1 else []
    for k, (ax, name) in enumerate(zip(axes.ravel(), names)):
        lo, hi = np.percentile(f[:, k], [0.5, 99.5]) if len(f) else (0, 1)
        if hi <= lo:
            hi = lo + 1
        x = np.linspace(lo, hi, 200)
        ax.plot(x, model.curve(name)(x), label="learned")
        if members:
            band = np.array([m.curve(name)(x) for m in members])
            ax.fill_between(x, np.quantile(band, 0.05, 0), np.quantile(band, 0.95, 0), alpha=0.3,
                            label="90% of members")
        if name in risk.DEFAULT_CURVES:  # the extra features (stop) have no hand-set curve
            ax.plot(x, risk.DEFAULT_CURVES[name](x), "--", label="hand-set default")
        ax2 = ax.twinx()
        ax2.hist(f[:, k], bins=30, color="grey", alpha=0.25)
        ax2.set_yticks([])
        ax.set_xlabel(f"{name} [{_UNITS.get(name, '1')}]")
        ax.set_ylabel("r_k")
        ax.set_zorder(ax2.get_zorder() + 1)
        ax.patch.set_visible(False)
    axes.ravel()[0].legend(fontsize=7)
    mean = model.mean() if pairs else model
    for ax, name in zip(axes.ravel()[len(names):], pairs):
        ka, kb, table, support = mean.pair_table(name)
        r = -np.expm1(-table[0])
        a, b = name.split(":")
        im = ax.imshow(np.ma.masked_where(~support, r).T, origin="lower", aspect="auto", cmap="viridis")
        ax.imshow(np.where(support, np.nan, 0.0).T, origin="lower", aspect="auto", cmap="Greys", alpha=0.25)
        ax.set_xticks(range(len(ka)), [f"{v:.2g}" for v in ka], fontsize=6, rotation=90)
        ax.set_yticks(range(len(kb)), [f"{v:.2g}" for v in kb], fontsize=6)
        ax.set_xlabel(f"{a} [{_UNITS.get(a, '1')}]")
        ax.set_ylabel(f"{b} [{_UNITS.get(b, '1')}]")
        ax.set_title(f"pair {name}: r", fontsize=9)
        fig.colorbar(im, ax=ax, fraction=0.05)
    fig.suptitle("Learned risk elements (grey: feature distribution of training states; pairs after "
                 "purification, white where no training state is)")
    fig.tight_layout()
    _save(fig, path)


def viewpoints(out_dir: Path, model, trials, plans: dict, ctx=None) -> None:
    """Table I-style reports (learned r_k) of the viewpoint paths, and where trials failed
    (``ctx``: the scene's FeatureContext, needed by a model with a ``tether_bend`` curve)."""
    vp = [(pid, p) for pid, p in plans.items() if str(p["family"]).startswith("viewpoint:")]
    texts = []
    if not vp:
        atomic.write_text(Path(out_dir) / "viewpoints.txt", "no viewpoint paths in this collection\n")
        return
    fig, axes = plt.subplots(len(vp), 1, figsize=(8, 3.2 * len(vp)), squeeze=False)
    for ax, (pid, p) in zip(axes[:, 0], vp):
        sel = np.flatnonzero(trials.path_id == pid)
        t = int(sel[0])
        feats = model.rows(ctx, trials.trial_cells(t), trials.trial_features(t))
        rep = risk.RiskReport.from_table(model.risk(feats), model.element_names)
        fails = trials.fail[sel]
        n = len(sel)
        interval = ""
        if getattr(model, "members", 1) > 1:
            _, lo, hi = model.interval(feats)
            _, mlo, mhi = model.interval(feats, dispersion=False)
            interval = f"; 90% interval {lo:.3f}-{hi:.3f}, of the members alone {mlo:.3f}-{mhi:.3f}"
        texts.append(
            f"{p['family']} (path {pid}, {len(feats)} states; observed failure rate "
            f"{(fails >= 0).mean():.3f} over {n} trials{interval})\n{rep.to_text()}\n"
        )
        idx = np.arange(len(feats))
        bottom = np.zeros(len(feats))
        for k, name in enumerate(model.element_names):
            ax.bar(idx, rep.table[:, k], bottom=bottom, label=name)
            bottom += rep.table[:, k]
        counts = np.bincount(fails[fails >= 0], minlength=len(feats)) / max(n, 1)
        ax.plot(idx, counts, "kD", label="observed failures at state / trials")
        ax.set_title(f"{p['family']}: predicted risk {rep.path_risk:.3f}, observed {(fails >= 0).mean():.3f}")
        ax.set_xlabel("state index")
        ax.set_ylabel("r_k (stacked)")
    axes[0, 0].legend(fontsize=7, ncol=4)
    fig.tight_layout()
    _save(fig, Path(out_dir) / "viewpoints.png")
    atomic.write_text(Path(out_dir) / "viewpoints.txt", "\n".join(texts))


def _scene_axes(fig, n: int, scene):
    axes = []
    occ = np.argwhere(scene.grid.occupied)
    pts = scene.grid.cell_to_world(occ[:: max(1, len(occ) // 1500)])
    for i in range(n):
        ax = fig.add_subplot(1, n, i + 1, projection="3d")
        ax.scatter(*pts.T, s=4, c="grey", alpha=0.18, depthshade=False)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
        axes.append(ax)
    return axes


def eval_paths(path: Path, scene, results: dict) -> None:
    """Each planner's path per task, states coloured by state risk (learned r_k)."""
    tasks = list(results["tasks"])
    fig = plt.figure(figsize=(6.5 * len(tasks), 6))
    axes = _scene_axes(fig, len(tasks), scene)
    cmap = plt.get_cmap("viridis")
    markers = {"risk_aware_learned": "o", "risk_aware_pessimistic": "D", "risk_aware_refined": "P",
               "risk_aware_default": "s", "additive": "^", "shortest": "x"}
    sc = None
    for ax, task in zip(axes, tasks):
        for m, d in results["tasks"][task].items():
            if "path" not in d:
                continue
            w = scene.grid.cell_to_world(np.asarray(d["path"]))
            ax.plot(*w.T, lw=1, alpha=0.6)
            sc = ax.scatter(*w.T, c=d["state_risk"], cmap=cmap, vmin=0, vmax=0.3, marker=markers.get(m, "o"),
                            s=25, label=f"{m} (pred {d['predicted_risk']:.2f}, obs {d['failure_rate']:.2f})")
        ax.set_title(f"to the {task} viewpoint")
        if ax.get_legend_handles_labels()[0]:  # no planned path among the methods: no legend
            ax.legend(fontsize=7, loc="upper left")
    if sc is not None:
        fig.colorbar(sc, ax=axes, shrink=0.6, label="state risk 1 - prod_k (1 - r_k)")
    _save(fig, path)


def eval_failures(path: Path, scene, results: dict) -> None:
    """Where trials failed (paper Fig. 9): marker size = number of failures at that state."""
    tasks = list(results["tasks"])
    fig = plt.figure(figsize=(6.5 * len(tasks), 6))
    axes = _scene_axes(fig, len(tasks), scene)
    for ax, task in zip(axes, tasks):
        for m, d in results["tasks"][task].items():
            if "path" in d:
                cells = [d["path"][i] for i in d["failed_states"]]
            else:
                cells = d.get("failed_cells", [])
            if not cells:
                continue
            uniq, counts = np.unique(np.asarray(cells), axis=0, return_counts=True)
            w = scene.grid.cell_to_world(uniq)
            ax.scatter(*w.T, s=10 + 200 * counts / counts.max(), alpha=0.6, label=f"{m} ({len(cells)} failures)")
        ax.set_title(f"failure locations, {task} viewpoint")
        if ax.get_legend_handles_labels()[0]:  # no failure at all: no legend
            ax.legend(fontsize=7, loc="upper left")
    _save(fig, path)


def eval_state_hazards(path: Path, results: dict) -> None:
    """Per planned path (one panel per task and planner): each state's predicted risk
    ``r_i`` (``state_risk``) against its observed hazard, the trials failing at the state
    over those reaching it, with Wilson 95% CIs (``state_hazard``). Closed-loop methods (no
    planned path) are left out."""
    cells = [(t, m, d) for t, per in results["tasks"].items() for m, d in per.items() if "state_hazard" in d]
    if not cells:
        raise ValueError("eval_state_hazards: no planned path with a state_hazard in results")
    tasks = list(dict.fromkeys(t for t, _, _ in cells))
    cols = max(sum(t == task for t, _, _ in cells) for task in tasks)
    fig, axes = plt.subplots(len(tasks), cols, figsize=(2.9 * cols, 2.6 * len(tasks)), squeeze=False, sharey=True)
    for r, task in enumerate(tasks):
        row = [(m, d) for t, m, d in cells if t == task]
        for c in range(cols):
            ax = axes[r, c]
            if c >= len(row):
                ax.set_axis_off()
                continue
            m, d = row[c]
            h = d["state_hazard"]
            i = np.arange(len(h["rate"]))
            seen = np.array([v is not None for v in h["rate"]])
            rate = np.array([v if v is not None else np.nan for v in h["rate"]], float)
            lo = np.array([v if v is not None else np.nan for v in h["ci_low"]], float)
            hi = np.array([v if v is not None else np.nan for v in h["ci_high"]], float)
            ax.errorbar(i[seen], rate[seen], yerr=[rate[seen] - lo[seen], hi[seen] - rate[seen]], fmt="o", ms=3,
                        capsize=1.5, lw=0.8, color="tab:red", label="observed hazard (95% CI)")
            ax.plot(i, d["state_risk"], "s-", ms=2.5, lw=1, color="tab:blue", label="predicted r_i")
            ax.set_title(f"{task} / {m}\npred {d['predicted_risk']:.3f}, obs {d['failure_rate']:.3f}", fontsize=8)
            ax.set_xlabel("state i", fontsize=8)
            ax.tick_params(labelsize=7)
            if c == 0:
                ax.set_ylabel("risk at state i", fontsize=8)
    axes[0, 0].legend(fontsize=6, loc="upper left")
    fig.tight_layout()
    _save(fig, path)


def learning_curve(path: Path, points: list[tuple], cfg, schedule: list[tuple]) -> None:
    """RL training: true success rate and mean progress towards the goal (share of the
    start distance covered) of recent training episodes against env steps, and the shaping
    weight's schedule ``(steps, weight)`` on a second axis."""
    pts = np.array(points, float)  # (steps, success rate, progress)
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    ax.plot(pts[:, 0], pts[:, 1], color="tab:blue", label="success rate")
    ax.plot(pts[:, 0], pts[:, 2], color="tab:orange", label="progress to goal")
    ax.set_xlabel("env steps")
    ax.set_ylabel("last 100 training episodes")
    ax.set_ylim(-0.02, 1.02)
    ax2 = ax.twinx()
    sched = np.array(schedule, float)
    ax2.plot(sched[:, 0], sched[:, 1], color="tab:grey", ls="--", label="shaping weight")
    ax2.set_ylabel("shaping weight [per cell]")
    ax2.set_ylim(bottom=0)
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, loc="upper right", fontsize=8)
    ax.set_title(f"{cfg.algo.upper()} on TetheredStair-v0, tasks {', '.join(cfg.tasks)}", fontsize=10)
    _save(fig, path)
