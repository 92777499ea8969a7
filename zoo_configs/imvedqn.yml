# IMVEDQN hyperparameters in rl-baselines3-zoo's format (hyperparams/<algo>.yml keyed by env id).
# Table I of the paper: Adam, learning rate 1e-4, gamma 0.95, refresh factor zeta (tau) 1e-2 every step,
# batch size 120. The rest is ours (see docs/differences.md). A YAML file cannot import the defaults, so
# it repeats them: SwarmAlloc-v0 is the pre-training's PRETRAIN_DEFAULTS (agents/upper/pretrain.py), and
# imve_starts, exploration_final_eps, the ensemble and the truncation are the one default of each
# (agents/upper/hyperparameters.py, agents/upper/truncation.py); tests/test_defaults.py checks both.
# Keyword arguments are YAML mappings, not Python strings: rl-zoo3 passes a mapping through as it is
# (it would eval() a string), so nothing in this file runs as code.

# Upper-layer pre-training (Algorithm 1, lines 1-5): E_pu = 300 rounds of I = 10 steps = 3000 steps at V10.
SwarmAlloc-v0:
  n_timesteps: 3000
  policy: SwarmQPolicy
  learning_rate: !!float 1e-4
  gamma: 0.95
  tau: 0.01
  target_update_interval: 1
  batch_size: 120
  buffer_size: 100000
  learning_starts: 200
  train_freq: 1
  gradient_steps: 4
  exploration_fraction: 0.3
  exploration_final_eps: 0.02
  loss: mse
  use_ensemble: false
  policy_kwargs: {net_arch: [64, 64], pooling: meanmax}

# Cross-training on the options wrapper: the ensemble sets H (eq. 21) and IMVE (eqs. 23-28) is on.
SwarmHRL-v0:
  n_timesteps: 6000
  policy: SwarmQPolicy
  learning_rate: !!float 1e-4
  gamma: 0.95
  tau: 0.01
  target_update_interval: 1
  batch_size: 120
  buffer_size: 100000
  learning_starts: 200
  train_freq: 1
  gradient_steps: 1
  exploration_fraction: 0.1
  exploration_final_eps: 0.02
  loss: mse
  use_ensemble: true
  imve_coef: 1.0
  imve_starts: 20
  ensemble_gradient_steps: 1
  ensemble_batch_size: 120
  ensemble_kwargs: {n_members: 5, hidden_sizes: [64, 64], learning_rate: !!float 1e-3}
  truncation_kwargs: {omega3: 1.0, h_base: 19.0, h_min: 13, h_max: 19, omega4: 1.0, n_base: 4.0, n_max: 4,
                      omega5: 1.0, w_base: 1.0, w_min: 0.1}
  policy_kwargs: {net_arch: [64, 64], pooling: meanmax}
