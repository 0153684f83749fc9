# python training/fit_risk.py --config configs/fit_interaction.yaml   (20.4 min on 2 cores)
# The default run's model (the six elements, the interaction element and the stop element;
# configs/fit_risk.yaml) fitted on five times its training paths. The plan draws its paths
# in order, so the first 160 training paths and their trials are those of configs/fit_risk.yaml.
name: interaction
seed: 0
collect:
  scene: configs/staircase.yaml
  out: runs/trials/interaction
  train_paths: 800      # fitting paths, split by path into train / validation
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
  interaction: true
  stop: true
