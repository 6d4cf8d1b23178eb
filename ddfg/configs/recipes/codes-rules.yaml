# HO-Predator-Prey on the env rules of the code behind the paper's curves (catch from the 4
# orthogonal cells only, moves into occupied cells allowed): DDFG at CP rank 2 with the
# paper's plain MSE, a per-episode action bias as exploration and a pessimistic loss late
# (experiments/log.md §11). On these rules a capture needs agents that keep catching, which
# per-step epsilon almost never does; rank-1 pairwise tables cannot value a joint catch under
# the plain loss (the rank-1 recipe needed an early optimistic loss and left the "never
# catch" plateau late: 218k, 344k, 674k). From scratch on seeds 3 and 4, which no run on
# these rules had used: first > 10 at 290k and 168k (the paper's 111k-289k), last 5% at 2M
# 56.3 and 56.2 (the paper's 44.7 ± 6.1). For these rules only: on the stated ones its late
# phase costs a dip and it stays below DCG (log §12). The rank-1 recipe of §4.7-§4.9 is this file
# plus algo.cp_rank=1 algo.td_over_weight=0.1 algo.td_over_weight_finish=1
# algo.td_over_anneal_start=300000 algo.td_over_anneal_steps=200000 on the command line.
#   ddfg train --config deploy/configs/recipes/codes-rules.yaml run.seed=K
env:
  catch_neighbourhood: 4
  mask_occupied: false
algo:
  cp_rank: 2                   # pair tables that can hold "both catch: good, one: bad"
  td_over_weight: 1.0          # the paper's plain MSE ...
  td_over_weight_finish: null
  td_over_late_weight: 3.0     # ... then pessimistic (the 0.25 expectile) once the bias
  td_over_late_start: 700000   # stops: a catch valued by its failures, the sure ones kept
  explore_bias_std: 3.0        # each training episode leans one way for its whole length
  explore_bias_anneal_start: 700000  # then off: by then the replay holds joint catches
  explore_bias_anneal_steps: 1       # and the bias adds only reckless ones
replay:                        # the replay its runs had
  q_episodes: 5000
  updates_per_round: 4
eval:
  factor_fraction: null      # its runs evaluated on training's 25 factors (default since 12-25: 84)
