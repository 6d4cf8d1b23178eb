# The rank-1 codes-rules recipe (ddfg/configs/recipes/codes-rules.yaml as it was before
# its CP rank 2, log §11: the defaults' rank 1 and optimistic loss) with its late phase
# tied to the greedy return instead of a fixed 700k: the bias stops and the pessimistic
# loss starts at the first
# evaluation from 700k on at which the last 10 evaluations average >= 20
# (experiments/log.md §4.12). On seeds 0 and 1
# that is where codes-rules.yaml switched anyway (716k and 700k in their runs: 14.4 and 26.9
# at 700k); seed 2 left the plateau only at 674k and was switched at 6.3 (§4.9).
#   ddfg train --config experiments/configs/codes-rules-switch.yaml run.seed=K   (repo root)
env:
  catch_neighbourhood: 4
  mask_occupied: false
algo:
  # the default's settings when it ran (before 2026-12-24; experiments/configs/rank1-optimistic.yaml)
  cp_rank: 1
  td_over_weight: 0.1
  td_over_weight_finish: 1.0
  explore_bias_std: 3.0
  explore_bias_anneal_start: 700000  # the earliest the late phase may start
  explore_bias_anneal_steps: 1
  td_over_anneal_start: 300000
  td_over_anneal_steps: 200000
  td_over_late_weight: 3.0
  td_over_late_start: 700000         # moves with the bias stop
  late_switch_return: 20.0           # mean greedy test return of ...
  late_switch_evals: 10              # ... the last 10 evaluations (20k env steps)
replay:
  q_episodes: 5000
  updates_per_round: 4
eval:
  factor_fraction: null      # its runs evaluated on training's 25 factors (default since 12-25: 84)
