"""Can any flown path be told apart from a baseline planner's? The best route on record per task.

Issue 29 asks the refined planner to be *strictly* above the additive planner, with disjoint
95% CIs, on every task where a planner succeeds more than 0.2 of the time. Whether that is
reachable depends on the scene: if no route is much safer than the additive planner's, no
planner can show it. This reads finished results (no trial is flown):

* ``refine.py``'s ``rounds.json``: every path it flew (planned paths, one-move detours, the
  rival planners' paths), each with its trials and observed failure rate;
* ``evaluate.py``'s ``results.json``: every planner's path on the evaluation seeds.

Per task it prints the baseline's success and Wilson CI (``--baseline``, default additive,
from ``results.json``), the least success a path flown ``--trials`` times (default: the
baseline's own) would need for its CI to lie wholly above the baseline's, and the best
flown path of either file (most successes over trials, ties to more trials) with its CI.

    python benchmarks/separable.py runs/refine/rounds.json [more rounds.json ...]
        --results runs/evaluate/results.json [--baseline additive] [--trials 200]

Per task it also splits each evaluated planner path's failures at its last state, the stop
at the viewpoint that every route to the task must make, from those before it
(``results.json``'s ``failed_states``): ``stop`` lists, per planner, the share of trials lost
before the stop and the stop's own failure rate among the trials that reach it, with its
Wilson CI; ``stop_bound`` is the success of a route that lost nothing before the stop and
stopped as well as the best stop seen (1 - the lowest stop rate), and
``stop_bound_reaches_needed`` whether even that would clear ``needed_success``. When the
stop dominates every route's failures, no choice of approach can separate one planner from
another.

Several ``rounds.json`` (refine runs on other models of the same scene) pool their routes: a
route is a route whatever model chose it. A path flown by more than one of them (same cells)
counts once, with its most-trials row.

One JSON line per task.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from training.metrics import wilson_interval


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rounds", nargs="+", help="rounds.json of training/refine.py (one or more)")
    ap.add_argument("--results", required=True, help="results.json of training/evaluate.py")
    ap.add_argument("--baseline", default="additive", help="method of results.json to separate from")
    ap.add_argument("--trials", type=int, default=None, help="trials of the hypothetical path (default: the baseline's)")
    a = ap.parse_args(argv)
    if a.trials is not None and not 1 <= a.trials <= 1_000_000:
        ap.error(f"--trials must be in 1..1000000, got {a.trials}")
    return a


def _read(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise ValueError(f"{path}: not a readable JSON file ({type(e).__name__}: {e})") from None


def flown_paths(rounds: list, results: dict) -> dict[str, list[dict]]:
    """Per task, every distinct flown path: ``{"source", "trials", "successes"}``.

    A refine path reused in a later round appears once (its row with the most trials);
    evaluation flights are kept apart from refine's (other seeds, another sample)."""
    out: dict[str, dict] = {}
    for r in rounds:
        key = ("refine", r["path_hash"])
        n = int(r["trials"])
        s = int(round((1.0 - float(r["observed"])) * n))
        best = out.setdefault(r["task"], {}).get(key)
        if best is None or n > best["trials"]:
            out[r["task"]][key] = {"source": f"refine:{r['kind']}:{r['path_hash']}", "trials": n, "successes": s}
    for task, methods in results["tasks"].items():
        for m, row in methods.items():
            if "path" not in row or row.get("predicted_risk") is None:
                continue  # closed-loop agents fly no fixed path
            out.setdefault(task, {})[("evaluate", m)] = {"source": f"evaluate:{m}", "trials": int(row["trials"]),
                                                        "successes": int(row["successes"])}
    return {t: list(v.values()) for t, v in out.items()}


def success_ci(successes, trials) -> tuple[np.ndarray, np.ndarray]:
    """Wilson 95% CI of a success rate (arrays or scalars)."""
    s, n = np.asarray(successes), np.asarray(trials)
    lo_fail, hi_fail = wilson_interval(n - s, n)
    return 1.0 - np.asarray(hi_fail), 1.0 - np.asarray(lo_fail)


def needed_success(baseline_successes: int, baseline_trials: int, trials: int) -> float | None:
    """Least success rate of ``trials`` flights whose Wilson 95% CI lies wholly above the
    baseline's; None when even every flight succeeding is not enough."""
    _, top = success_ci(baseline_successes, baseline_trials)
    k = np.arange(trials + 1)
    low, _ = success_ci(k, np.full(trials + 1, trials))
    ok = np.flatnonzero(low > top)
    return None if len(ok) == 0 else float(k[ok[0]] / trials)


def stop_split(methods: dict) -> list[dict]:
    """Per evaluated planner path of one task (a row with ``path`` and ``failed_states``):
    ``before_stop`` (share of all trials failing before the last state), ``stop_failures``
    of ``stop_reached`` trials reaching it, ``stop_rate`` and its Wilson 95% ``stop_ci``."""
    out = []
    for m, row in methods.items():
        if "path" not in row or row.get("predicted_risk") is None or "failed_states" not in row:
            continue
        n, last = int(row["trials"]), len(row["path"]) - 1
        if n < 1 or last < 0:
            raise ValueError(f"method {m!r}: needs trials >= 1 and a path of at least one state, got {n} and {last + 1}")
        try:
            states = [int(i) for i in row["failed_states"]]
        except (TypeError, ValueError):
            raise ValueError(f"method {m!r}: failed_states must be state indices, got "
                             f"{str(row['failed_states'])[:60]}") from None
        if len(states) != n - int(row["successes"]) or any(not 0 <= i <= last for i in states):
            raise ValueError(f"method {m!r}: failed_states must hold one state index in 0..{last} per failed trial "
                             f"({n - int(row['successes'])}), got {len(states)} entries")
        at_stop = sum(i == last for i in states)
        reached = n - (len(states) - at_stop)
        ci = [float(x) for x in wilson_interval(at_stop, reached)] if reached else None
        out.append({"method": m, "states": last + 1, "before_stop": (len(states) - at_stop) / n,
                    "stop_failures": at_stop, "stop_reached": reached,
                    "stop_rate": at_stop / reached if reached else None, "stop_ci": ci})
    return out


def main(argv: list[str] | None = None) -> list[dict]:
    a = parse(argv)
    rounds = [row for f in a.rounds for row in _read(Path(f))]
    results = _read(Path(a.results))
    try:
        paths = flown_paths(rounds, results)
        out = []
        for task, methods in results["tasks"].items():
            if a.baseline not in methods:
                raise ValueError(f"{a.results}: task {task!r} has no method {a.baseline!r} "
                                 f"(it has {sorted(methods)})")
            b = methods[a.baseline]
            n_b, s_b = int(b["trials"]), int(b["successes"])
            n = a.trials or n_b
            flown = paths.get(task, [])
            if not flown:
                raise ValueError(f"task {task!r}: no flown path on record (no refine row, no planned path in {a.results})")
            best = max(flown, key=lambda p: (p["successes"] / p["trials"], p["trials"]))
            need = needed_success(s_b, n_b, n)
            row = {"task": task, "baseline": a.baseline, "baseline_success": s_b / n_b,
                   "baseline_ci": [float(x) for x in success_ci(s_b, n_b)],
                   "trials": n, "needed_success": need, "paths_on_record": len(flown),
                   "best": best["source"], "best_success": best["successes"] / best["trials"],
                   "best_trials": best["trials"],
                   "best_ci": [float(x) for x in success_ci(best["successes"], best["trials"])],
                   "any_reaches_needed": need is not None and any(p["successes"] / p["trials"] >= need for p in flown)}
            stops = stop_split(methods)
            rates = [x["stop_rate"] for x in stops if x["stop_rate"] is not None]
            bound = 1.0 - min(rates) if rates else None
            row |= {"stop": stops, "stop_bound": bound,
                    "stop_bound_reaches_needed": None if bound is None else (need is not None and bound >= need)}
            print(json.dumps(row))
            out.append(row)
    except (KeyError, TypeError, AttributeError) as e:
        raise ValueError(f"{' '.join(a.rounds)} / {a.results}: not refine.py's rounds.json and evaluate.py's results.json "
                         f"(missing {e})") from None
    return out


if __name__ == "__main__":
    from training.log import run_cli

    run_cli(main)
