# Candidate (issue 34, item 2; experiments/log.md §11): DDFG with CP rank 2 on the code's
# rules. Rank 2 lets the plain MSE value a joint catch (rank-1 pairwise tables cannot hold
# "both catch: good, one: bad"), so the early optimism of recipes/codes-rules.yaml is not
# needed; the per-episode bias is still the exploration on these rules, and the late
# pessimism (the 0.25 expectile) starts where the bias stops, as in that recipe.
#   ddfg train --config experiments/configs/rank2-codes-rules.yaml run.seed=K   (repo root)
env:
  catch_neighbourhood: 4
  mask_occupied: false
algo:
  cp_rank: 2
  td_over_weight: 1.0          # the paper's plain MSE ...
  td_over_weight_finish: null
  td_over_late_weight: 3.0     # ... then pessimistic once the bias stops
  td_over_late_start: 700000
  explore_bias_std: 3.0
  explore_bias_anneal_start: 700000
  explore_bias_anneal_steps: 1
