"""Which physics makes which factor risky: the failure profile with each stochastic channel
switched off in turn, and with every channel off but localisation noise.

Runs :func:`failure_profile.main` (same families, same seeds) once per setting: all
channels on, each of ``failure_profile.CHANNELS`` off (turbulence, the wake, localisation,
snags, the cable itself), ``localisation_only``, ``still_air`` (turbulence, localisation
and the wake off) and, with every channel on, each switchable failure detector the other
way (``no_near_collision``, ``no_loss_of_control``, ``with_oscillation``). Prints one JSON
line: per setting, per family and level, the failure rate with its 95% Wilson CI; issue
17's check (near obstacles, the reversals and the sqrt3-cell line against the straight
face line, CIs not overlapping) and issue 27's (in still air every turn level succeeds at
least 95% of the time).

    python benchmarks/ablation.py [--trials 200] [--workers 2] [--physics OVERLAY]
        [--only near_obstacle turn action_length ...] [--out runs/ablation]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import failure_profile as fp  # noqa: E402

from training.atomic import prepare_out, write_text  # noqa: E402

DEFAULT_PHYSICS = None


STILL_AIR = ("turbulence", "localisation", "wake")
"""Channels off in ``still_air``: nothing disturbs the flight but the cable and its snags."""


def settings() -> dict[str, dict]:
    """Setting name -> ``{"off": channels switched off, "detectors": detectors on or None}``
    (None: the config's own, ``failure.detectors``)."""
    from envs.config import SWITCHABLE_DETECTORS, FailureConfig

    default = tuple(FailureConfig().detectors)
    out: dict[str, dict] = {"all_on": {"off": (), "detectors": None}}
    out.update({f"no_{ch}": {"off": (ch,), "detectors": None} for ch in fp.CHANNELS})
    out["localisation_only"] = {"off": tuple(ch for ch in fp.CHANNELS if ch != "localisation"), "detectors": None}
    out["still_air"] = {"off": STILL_AIR, "detectors": None}
    for det in SWITCHABLE_DETECTORS:  # each detector switched the other way, all channels on
        on = tuple(d for d in default if d != det) if det in default else default + (det,)
        out[f"{'no' if det in default else 'with'}_{det}"] = {"off": (), "detectors": on}
    return out


def above(a: dict, b: dict) -> bool:
    """``a`` fails more often than ``b`` with non-overlapping 95% CIs."""
    return a["ci95"][0] > b["ci95"][1]


def target(profile: dict) -> dict:
    """Issue 17's check on one profile (needs the near_obstacle family)."""
    near = profile.get("near_obstacle")
    if not near:
        return {"checked": False}
    return {
        "checked": True,
        "reversal_above_straight": above(near["reversal"], near["straight"]),
        "reversal_diag_above_straight": above(near["reversal_diag"], near["straight"]),
        "sqrt3_above_straight": above(near["sqrt3"], near["straight"]),
    }


def turns_recover(profile: dict, floor: float = 0.95) -> dict:
    """Issue 27's check: in still air every turn level succeeds at least ``floor`` of the time
    (the vehicle recovers from its lag at a sharp turn)."""
    turn = profile.get("turn")
    if not turn:
        return {"checked": False}
    rates = {k: 1.0 - v["rate"] for k, v in turn.items()}
    return {"checked": True, "success": rates, "all_at_least": floor, "met": all(r >= floor for r in rates.values())}


def main(trials: int = 200, workers: int = 2, physics: str | None = DEFAULT_PHYSICS, only=None, out: str | None = None,
         which=None) -> dict:
    """The profile per channel setting (``which``: a subset of :func:`settings`' names)."""
    if trials < 1:
        raise ValueError(f"--trials must be >= 1, got {trials}")
    known = settings()
    unknown = sorted(set(which or ()) - set(known))
    if unknown:
        raise ValueError(f"unknown setting(s) {unknown}; settings are {sorted(known)}")
    res: dict = {"trials": trials, "physics": physics, "settings": {}}
    for name, st in known.items():
        if which and name not in which:
            continue
        prof = fp.main(trials, workers, viewpoint_trials=0, physics=physics, off=st["off"], quiet=True, only=only,
                       detectors=st["detectors"])
        res["settings"][name] = {"off": list(st["off"]), "detectors": st["detectors"] and list(st["detectors"]),
                                 "profile": prof, "target": target(prof)}
    if "localisation_only" in res["settings"]:
        res["target_localisation_only"] = res["settings"]["localisation_only"]["target"]
    if "still_air" in res["settings"]:
        res["turns_recover_still_air"] = turns_recover(res["settings"]["still_air"]["profile"])
    if out is not None:
        d = prepare_out(out)
        write_text(d / "ablation.json", json.dumps(res, indent=1))
    return res


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--physics", default=DEFAULT_PHYSICS, help="simulator overlay merged over the scene file")
    ap.add_argument("--only", nargs="*", default=None, help="families to fly (default all)")
    ap.add_argument("--out", default=None, help="also write ablation.json here")
    ap.add_argument("--settings", nargs="*", default=None,
                    help="channel settings to run (default all: all_on, each channel off, localisation_only)")
    a = ap.parse_args()
    try:
        print(json.dumps(main(a.trials, a.workers, a.physics, a.only, a.out, a.settings)))
    except ValueError as e:
        raise SystemExit(f"error: {e}") from None
