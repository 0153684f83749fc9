# Small end-to-end runs of the three jobs, one section each:
#   python training/fit_risk.py  --config configs/quick.yaml   (< 2 min on 2 cores)
#   python training/train_rl.py  --config configs/quick.yaml   (< 3 min)
#   python training/evaluate.py  --config configs/quick.yaml
fit:
  name: quick
  collect:
    out: runs/trials/quick
    train_paths: 16
    train_trials: 5
    eval_paths: 4
    eval_trials: 20
    max_states: 12
    shard_trials: 20
  model:
    max_epochs: 60
    patience: 10
rl:
  name: rl_quick
  total_timesteps: 1024
  n_envs: 2
  n_steps: 128
  batch_size: 64
  checkpoint_every: 1000
evaluate:
  name: eval_quick
  trials: 20
  fit_run: runs/quick
  rl_run: runs/rl_quick
  methods: [risk_aware_learned, risk_aware_default, additive, shortest, rl, rl_stochastic]  # no per-task agents here
