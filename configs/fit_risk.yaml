# python training/fit_risk.py  (defaults: training.fit_risk.FitConfig; this file overrides)
name: default
seed: 0
collect:
  scene: configs/staircase.yaml
  out: runs/trials/default
  # Rebalanced for the decomposable model (issue 28): four times the training paths at half
  # the trials each (3200 trials, 1600 before). Paths, not trials per path, are what the
  # pair elements need (a pair table has up to 16 x 16 cells); the job stays under 15 min.
  train_paths: 480      # fitting paths, split by route into train / validation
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
# A second training collection in the staircase with the camera boom low (configs/
# staircase_boom.yaml): in the staircase itself every occluded cell is one the taut tether
# reaches bent, so its trials cannot tell the visibility element from the tether-bend element
# (a fit validated on unseen routes put all occlusion risk on the bend, and missed transfer).
# Its paths only train; the held-out paths stay the staircase's. 480 + 320 training paths
# (640 before, all in the staircase): the geometry is the same, so the boom's paths teach
# every other element as well; the job stays under 15 min.
extra_train:
  - scene: configs/staircase_boom.yaml
    out: runs/trials/boom
    seed: 1             # its own draw of paths and trial seeds (eval paths on its routes are dropped)
    train_paths: 320
    train_trials: 5
    eval_paths: 0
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
  # Chosen on validation routes of both scenes (2026-12-24, `python studies/setting_choice.py`
  # over fits at 0.001 / 0.003 / 0.01 / 0.03; docs/learned-risk.md): the largest roughness
  # penalty within one standard error of the best outcome NLL (0.01: +0.0009 +- 0.0068 nats
  # per trial over 0.001; 0.03: +0.023 +- 0.013). The bend stays: without it the outcome NLL
  # is 0.013 +- 0.006 worse at 0.01.
  smooth: 0.01
  # The intervals' path over-dispersion: the upper end of its 90% profile-likelihood
  # interval, not its MLE (5 trials per validation path determine phi poorly).
  dispersion_confidence: 0.9
