# PPO-CMA+IL, the thesis's Table III and Hamalainen et al.'s defaults. Validated by
# drl_agents.ppo_cma.PpoCmaConfig.
steps_per_iteration: 4096
minibatch_size: 512
minibatches_per_update: 100   # per network (critic, variance, mean) and iteration
history: 12                   # H: iterations the variance network learns from
learning_rate: 0.0005         # Adam, all three networks
gamma: 0.99
gae_lambda: 0.95
hidden: 128                   # 2 hidden layers of leaky ReLU units
min_sigma: 0.01
init_sigma_fraction: 0.5      # initial sd = half the action range
mirror_kernel_sigma: 1.0
critic_time_scale: 0.001
