# An ITM run (Algorithm 1) as a config file: swarm-hrl train --config zoo_configs/itm.yml
# One top-level key, `itm:`, holding a preset, an ablation and any ITMConfig field
# (agents/hrl/config.py documents each); the fields override the preset. This file is the quick
# preset written out: the demo's budgets on V10. swarm-hrl tune writes its best trial in this form.
itm:
  preset: quick
  ablation: none
  scenario: V10
  e_pu: 150                 # E_pu, upper pre-training rounds
  e_pl: 3                   # E_pl, lower pre-training episodes of every batched world
  e_c: 6                    # E_c, cross-training episodes
  checkpoint_every: 2
  cross_train_upper: true   # anchored to the pre-trained allocation (upper_kwargs.anchor_coef)
  truncation: {h_base: 19.0, omega3: 4.0, h_min: 13, h_max: 19}    # eq. 21
  ensemble: {n_members: 5, hidden_sizes: [64, 64]}
