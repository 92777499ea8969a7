# An ITM run (Algorithm 1) as a config file: swarm-hrl train --config zoo_configs/itm.yml
# One top-level key, `itm:`, holding a preset, an ablation and any ITMConfig field
# (agents/itm/config.py documents each); the fields override the preset. This file is the quick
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
  features: extended        # the upper layer's candidate rows (paper: eqs. 2-3 alone)
  upper_pretrain: imitation # phase 1: DAgger of the threshold rule (eq4: Algorithm 1's eq. 4)
  imitation_iterations: 2
  imitation_games: 32
  imitation_updates: 1000
  lower_action_head: intercept   # the lower actors start at the interception teacher
  # eqs. 21, 23, 28 spanning V-hat's scale 1.3-2.5: H in [4, 8], N in [1, 4], w-hat in [0.1, 1]
  truncation: {omega3: 3.333, h_base: 12.333, h_min: 4, h_max: 8, omega4: 2.5, n_base: 7.25, n_max: 4,
               omega5: 0.75, w_base: 1.975, w_min: 0.1}
  ensemble: {n_members: 5, hidden_sizes: [64, 64]}
