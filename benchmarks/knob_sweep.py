"""The difficulty knob: failure rate of the two viewpoint paths per ``disturbances.turbulence_level``.

    python benchmarks/knob_sweep.py [--levels 1 2 3 4] [--trials 60] [--workers 2] [--out runs/knob_sweep]

``turbulence_level`` is the one setting allowed to set the overall failure rate (a factor on
every turbulent force and torque and on the gusts' tug on the cable). It is set once, from
this sweep, so that the two good viewpoint paths (:func:`envs.reference_paths`) fail in the
range the paper saw for good paths (roughly 20-80%). Every level flies the same seeds
0..trials-1. Prints one JSON line: per level, each path's failure rate with its Wilson 95%
CI and the failure reasons.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import failure_profile as fp  # noqa: E402

from training.atomic import prepare_out, write_text  # noqa: E402


def main(levels=(1.0, 2.0, 3.0, 4.0), trials: int = 60, workers: int = 2, out: str | None = None) -> dict:
    if trials < 1:
        raise ValueError(f"--trials must be >= 1, got {trials}")
    if not levels or any(not (lv >= 0) for lv in levels):
        raise ValueError(f"--levels must be numbers >= 0, got {list(levels)}")
    res: dict = {"trials": trials, "levels": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for lv in levels:
            overlay = Path(tmp) / f"level_{lv}.yaml"
            overlay.write_text(f"disturbances:\n  turbulence_level: {float(lv)}\n")
            prof = fp.main(trials, workers, viewpoint_trials=trials, physics=str(overlay), quiet=True,
                           only=["viewpoints"])
            res["levels"][str(lv)] = {k: {f: v[f] for f in ("rate", "ci95", "reasons") if f in v}
                                      for k, v in prof["viewpoints"].items()}
    if out is not None:
        write_text(prepare_out(out) / "knob_sweep.json", json.dumps(res, indent=1))
    return res


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--levels", type=float, nargs="+", default=[1.0, 2.0, 3.0, 4.0])
    ap.add_argument("--trials", type=int, default=60)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    try:
        print(json.dumps(main(a.levels, a.trials, a.workers, a.out)))
    except ValueError as e:
        ap.error(str(e))
