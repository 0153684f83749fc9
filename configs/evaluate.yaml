# python training/evaluate.py  (defaults: training.evaluate.EvalConfig; this file overrides)
name: evaluate
tasks: [green, red]
methods: [risk_aware_learned, risk_aware_pessimistic, risk_aware_refined, risk_aware_default, additive, shortest, rl, rl_stochastic, rl_per_task]
planner:
  kappa: 1.0        # risk_aware_pessimistic: mean + kappa std of the ensemble at every knot
trials: 200
seed: 1000
fit_run: runs/default       # python training/fit_risk.py (the main job: six elements + interaction)
refined_run: runs/refine   # python training/refine.py (risk_aware_refined)
predict_with: refined      # the model that predicts the hand-set, additive and shortest paths' risk
rl_run: runs/rl
rl_task_runs:      # rl_per_task: agents trained on one task each
  green: runs/rl_green   # python training/train_rl.py --out runs/rl_green "tasks=[green]"
  red: runs/rl_red       # python training/train_rl.py --out runs/rl_red "tasks=[red]"
rl_max_steps: 40
