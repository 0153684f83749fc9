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
