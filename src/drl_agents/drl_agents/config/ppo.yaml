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
n_steps: 2048        # steps per rollout (Table II: "X"; 2048 learnt faster than 1024 and 4096 here)
learning_rate: 0.0003
gae_lambda: 0.95
# Beyond Table II, SB3's advice for continuous control. Measured here (seed 0, episodes of
# the mean action; a random policy lasts 0.73 s): Table II alone 0.55 s after 60k steps;
# with these three and the action rescaling 1.02 s after 100k (0.82 s with n_steps 1024).
log_std_init: -1.0             # initial action sd 0.37 of the [-1, 1] range (SB3's default 1.0)
normalize_observations: true   # VecNormalize running observation scaling
normalize_rewards: true        # and return scaling
# and PPO acts in [-1, 1], rescaled to the action bounds (drl_agents.train.make_env).
