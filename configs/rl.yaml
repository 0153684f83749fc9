# python training/train_rl.py  (defaults: training.train_rl.RLConfig; this file overrides)
name: rl
algo: ppo
tasks: [green, red]
total_timesteps: 40000
n_envs: 2
seed: 0
max_episode_steps: 40
n_steps: 256
batch_size: 128
checkpoint_every: 5000
shaping: 0.05        # potential-based, per cell of free-space distance to the goal (optimal policy unchanged)
