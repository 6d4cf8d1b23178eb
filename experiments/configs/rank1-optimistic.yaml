# The default DDFG before 2026-12-24 (its results: README's and docs/results.md's rows
# "DDFG, rank 1, optimistic loss"): CP rank 1, the optimistic Q loss (TD errors above the
# target weigh 0.1) annealed to the paper's MSE over 300k-1M env steps, epsilon-greedy only,
# a Q replay of 5000 episodes, 4 gradient steps per 4 new episodes.
#   ddfg train --config experiments/configs/rank1-optimistic.yaml run.seed=K
algo:
  cp_rank: 1
  td_over_weight: 0.1
  td_over_weight_finish: 1.0
  td_over_anneal_start: 300000
  td_over_anneal_steps: 700000
  explore_bias_std: 0.0
  explore_bias_anneal_start: 0
  explore_bias_anneal_steps: 0
replay:
  q_episodes: 5000
  updates_per_round: 4
eval:
  factor_fraction: null      # its runs evaluated on training's 25 factors (default since 12-25: 84)
