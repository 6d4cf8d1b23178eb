# A lead for item 2 (b) of issue 34, not a recipe: rank2-stated.yaml (CP rank 2, the plain
# MSE, DCG's Q replay of 500 episodes) plus the per-episode action bias early only (sigma 3,
# falling to 0 over 100k-200k). With replay 500 alone seed 0 reached 53.6 at 500k but seed 1
# never left the plateau (experiments/log.md §12): the bias finds the first joint catches
# (first > 10 at 42k with it, st-r2b-s0) and the small replay forgets its reckless ones soon
# after it stops.
#   ddfg train --config experiments/configs/rank2-stated-bias.yaml run.seed=K
algo:
  cp_rank: 2
  td_over_weight: 1.0
  td_over_weight_finish: null
  explore_bias_std: 3.0
  explore_bias_anneal_start: 100000
  explore_bias_anneal_steps: 100000
replay:
  q_episodes: 500
  updates_per_round: 4           # the default's when it ran (now 8)
eval:
  factor_fraction: null      # its runs evaluated on training's 25 factors (default since 12-25: 84)
