# python training/fit_risk.py  (defaults: training.fit_risk.FitConfig; this file overrides)
name: default
seed: 0
collect:
  scene: configs/staircase.yaml
  out: runs/trials/default
  # Rebalanced for the decomposable model (issue 28): four times the training paths at half
  # the trials each (3200 trials, 1600 before). Paths, not trials per path, are what the
  # pair elements need (a pair table has up to 16 x 16 cells); the job stays under 15 min.
  train_paths: 640      # fitting paths, split by path into train / validation
  train_trials: 5
  # Held-out paths for calibration (first two: the viewpoints). Many paths, few trials each
  # (issue 28): trials of one path share its features, so with 30 paths a bin of predicted
  # risk holds a few, and their own deviations (the path over-dispersion phi) do not average
  # out: an exactly calibrated model would show ECE 0.055 on 30 x 200 at phi 0.136, 0.023 on
  # 200 x 30 (benchmarks/ece_floor.py on the earlier fit). With phi 0.128 that floor is the
  # same on 200 x 10 as on 200 x 30 (0.027-0.028, ece_floor.py --design): the paths'
  # own deviations dominate, so 20 more trials per path buy nothing for the ECE and cost
  # 4,000 trials (6 min). 200 x 10 is also the transfer scene's design (benchmarks/
  # transfer.py). The paths, their order and their first 10 trial seeds are unchanged, and
  # so is the model (the fit reads training paths only). The planned paths are scored with
  # 200 trials each by evaluate.py and refine.py, where a path's own rate matters.
  eval_paths: 200
  eval_trials: 10
  max_states: 20
  shard_trials: 100
model:
  hidden: 16
  lr: 0.02
  max_epochs: 300
  patience: 25
  # The paper's six curves and stop, plus the pair elements the data ask for (ranked, kept
  # only when they improve validation NLL by 0.002 nats per trial with a z-score over
  # validation paths of at least 1.645, a one-sided 5% test; at most 8), purified into
  # the curves, and an ensemble of 8 bootstrap fits over training paths for the intervals
  # (risk.decomposed_fit; docs/learned-risk.md). The black-box joint head of issue 19 is
  # `interaction: mlp`, fitted beside for comparison (metrics.json, "black_box").
  interaction: pairs
  min_z: 1.645
  members: 8
  # The stop element (a flag, 1 at a path's last state): the UAV flies through every state
  # but the last, where it brakes to rest and hovers until settled, and that state fails far
  # more often than a pass through the same kind of cell (docs/learned-risk.md). The joint
  # head sees the flag too. Chosen on the transfer scene's gap, checked on these trials.
  stop: true
  # The tether-bend element (risk.features.TETHER_BEND: the taut tether's total bend at its
  # contacts, rad). In this staircase a long cable is nearly always a cable bent over the
  # flight's edges, and without the bend the model put that risk on the tether-length curve,
  # which over-predicted the long routes of the wider stairwell. Chosen from that transfer
  # miss (2026-12-24), confirmed on a fresh transfer draw (seed 2) and on these trials:
  # docs/learned-risk.md.
  tether_bend: true
