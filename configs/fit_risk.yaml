# python training/fit_risk.py  (defaults: training.fit_risk.FitConfig; this file overrides)
name: default
seed: 0
collect:
  scene: configs/staircase.yaml
  out: runs/trials/default
  train_paths: 160      # fitting paths, split by path into train / validation
  train_trials: 10
  eval_paths: 30        # held-out paths for calibration (first two: the viewpoints)
  eval_trials: 200
  max_states: 20
  shard_trials: 100
model:
  hidden: 16
  lr: 0.02
  max_epochs: 300
  patience: 25
  # The six elements plus the interaction element (a joint head over a state's six
  # features). Chosen by validation likelihood: on these trials, fit seeds 0-3, validation
  # NLL 1.71-1.99 with it against 2.39-2.62 for the paper's six alone (held-out ECE
  # 0.023-0.042 against 0.044-0.066; README, Learned risk).
  interaction: true
  # The stop element (a flag, 1 at a path's last state): the UAV flies through every state
  # but the last, where it brakes to rest and hovers until settled, and that state fails far
  # more often than a pass through the same kind of cell (docs/learned-risk.md). The joint
  # head sees the flag too. Chosen on the transfer scene's gap, checked on these trials.
  stop: true
