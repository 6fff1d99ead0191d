algo: ppo
n_envs: 1
seed: 0
steps: 3000000
