# python training/refine.py  (defaults: training.refine.RefineConfig; this file overrides)
name: refine
fit_run: runs/default      # the main job's model: python training/fit_risk.py
scene: configs/staircase.yaml
tasks: [green, red]
# the other planners' paths (no learned model: the same every round), flown `trials` times
# each, trained on and checked beside the learned planner's: the routes it must rank right
rivals: [risk_aware_default, additive, shortest]
rounds: 4                  # round cap
trials: 200                # of each planned path per round (as many as evaluate.py flies)
neighbours: 2              # one-move detours of each planned path, flown beside it
detour_trials: 60          # of each detour per round
kappa: 0.0                 # plan on the mean model (what risk_aware_learned plans on)
seed: 2029
eval_seed: 1000            # evaluate.py's seeds of the tasks are never flown here
eval_trials: 200
