# PPO+IL (stable-baselines3 PPO), the thesis's Table II. Validated by drl_agents.train.PpoConfig.
hidden: 312          # 2 hidden layers of 312 tanh units
activation: tanh
clip_range: 0.2
batch_size: 512
n_epochs: 4          # "PPO optimisations per epoch"
ent_coef: 0.01
gamma: 0.999
target_kl: 0.9       # "PPO delta": upper bound on the size of the policy update
# Table II's "parameter noise: yes": SB3's nearest is gSDE (use_sde: true), whose noise sums
# over the 312 tanh features: its initial action sd measured 4.7 on this environment (1.0
# without), against action ranges of 1 and 2, and it did not learn a 2-D bandit here, so
# exploration is SB3's state-independent Gaussian.
use_sde: false
n_steps: 4096        # steps per rollout (Table II: "X")
learning_rate: 0.0003
gae_lambda: 0.95
