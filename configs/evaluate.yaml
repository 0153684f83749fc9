# python training/evaluate.py  (defaults: training.evaluate.EvalConfig; this file overrides)
name: evaluate
tasks: [green, red]
methods: [risk_aware_learned, risk_aware_default, additive, shortest, rl, rl_stochastic]
trials: 200
seed: 1000
fit_run: runs/default
rl_run: runs/rl
rl_max_steps: 40
