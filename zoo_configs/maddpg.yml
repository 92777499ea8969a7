# MADDPG (agents.lower.MADDPG), lower layer of UQ-HRL on SwarmPath-v0: rl-baselines3-zoo format.
# Table I (lower layer): lr 1e-3, gamma 0.99, zeta = tau 0.01, batch 1256, Adam.
# Exploration is MADDPG's own decaying Gaussian noise (noise_std -> noise_std_final): do not set
# rl-zoo's `noise_type`, which builds noise of shape action_space.shape[0] (wrong for (I, 2)
# actions; MADDPG rejects it with a ValueError).
SwarmPath-v0:
  env_wrapper: []
  n_envs: 8
  n_timesteps: !!float 4.8e4     # E_pl = 20 episodes of T_l = 300 steps in each of 8 worlds
  policy: 'MlpPolicy'
  learning_rate: !!float 1e-3
  buffer_size: 1000000
  learning_starts: 1256
  batch_size: 1256
  tau: 0.01
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  noise_std: 0.3
  noise_std_final: 0.05
  noise_decay_fraction: 0.5
  max_grad_norm: 1.0
  policy_kwargs: {net_arch: [64, 64], share_actor: level}   # a mapping: rl-zoo3 would eval() a string
  env_kwargs:
    scenario: V10
