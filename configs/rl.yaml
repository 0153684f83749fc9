# python training/train_rl.py  (defaults: training.train_rl.RLConfig; this file overrides)
name: rl
algo: ppo
tasks: [green, red]
total_timesteps: 100000
n_envs: 2
seed: 0
max_episode_steps: 40
n_steps: 256
batch_size: 128
checkpoint_every: 5000
shaping: 0.05        # progress shaping per cell gained towards the goal (training only)
shaping_until: 0.75  # ... decaying linearly to 0 at 75% of the run; the rest trains on the true reward
ent_coef: 0.01
