# A lead for item 2 (b) of issue 34, not a recipe: DDFG on the paper's stated rules (the
# default env) at CP rank 2 with the paper's plain MSE and DCG's Q replay of 500 episodes
# (experiments/log.md §12). Seed 0: 53.6 at 500k (DCG 52.8 ± 0.4; rank 2 with the default
# replay of 5,000: 50.3). Wants 2 seeds to 1M and 2M before it could be the default.
#   ddfg train --config experiments/configs/rank2-stated.yaml run.seed=K
algo:
  cp_rank: 2
  td_over_weight: 1.0
  td_over_weight_finish: null
  # the default's other settings when it ran (before 2026-12-24; experiments/configs/rank1-optimistic.yaml)
  explore_bias_std: 0.0
  explore_bias_anneal_start: 0
  explore_bias_anneal_steps: 0
replay:
  q_episodes: 500
  updates_per_round: 4
eval:
  factor_fraction: null      # its runs evaluated on training's 25 factors (default since 12-25: 84)
