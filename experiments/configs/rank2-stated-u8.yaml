# Issue 34 item 2's lead, the default DDFG's training since 2026-12-24 (deploy/configs/algos/
# ddfg.yaml sets the same, and since 2026-12-25 evaluates on 84 factors, log §18; kept as the
# file its runs st-r2u8-sK, cr-u8-sK were started with):
# rank2-stated-bias.yaml (CP rank 2, the plain MSE, DCG's Q replay of 500 episodes, the
# per-episode action bias until 100k-200k) with two gradient steps per new episode instead
# of one (replay.updates_per_round=8). Stated rules, seeds 0 and 1: 53.3, 52.8 at 500k (DCG
# 52.8 ± 0.4), 55.5, 55.4 at 1M (DCG 56.7, one seed), 2M: experiments/log.md §14. The code's
# rules (seeds 5, 6): past 10 at 216k, 218k.
#   ddfg train --config experiments/configs/rank2-stated-u8.yaml run.seed=K
algo:
  cp_rank: 2
  td_over_weight: 1.0
  td_over_weight_finish: null
  explore_bias_std: 3.0
  explore_bias_anneal_start: 100000
  explore_bias_anneal_steps: 100000
replay:
  q_episodes: 500
  updates_per_round: 8
eval:
  factor_fraction: null      # its runs evaluated on training's 25 factors (default since 12-25: 84)
