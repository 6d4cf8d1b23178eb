# HO-Predator-Prey on the env rules of the code behind the paper's curves (catch from the 4
# orthogonal cells only, moves into occupied cells allowed), with the exploration that takes
# our DDFG off the "never catch" plateau there (experiments/log.md §4.7). On these rules a
# capture needs agents that keep catching; per-step epsilon almost never does that.
# Without the late pessimism (ebT3off-4-s0/1): 20.4 and 27.0 at 1M, the paper's 32.7 ± 11.6,
# and seed 0 run on falls back into reckless catching after 1.1M. With it (p700-4-s0/1,
# branched at 700k): 54.0 and 53.9 at 2M, the paper's 44.7 (experiments/log.md
# §4.8); two seeds, the ones it was found on. From scratch on seed 2 it leaves the plateau
# only at 674k, is at 6.4 at 979k and 49.0 at 2M (§4.9): the fixed 700k switch costs it the track.
#   ddfg train --config deploy/configs/recipes/codes-rules.yaml run.seed=K
env:
  catch_neighbourhood: 4
  mask_occupied: false
algo:
  explore_bias_std: 3.0        # each training episode leans one way for its whole length
  explore_bias_anneal_start: 700000  # then off: by then the replay holds joint catches
  explore_bias_anneal_steps: 1       # and the bias adds only reckless ones
  td_over_anneal_start: 300000 # the optimistic loss finds the first captures; gone by 500k,
  td_over_anneal_steps: 200000 # else the greedy agents catch wherever they can (reckless)
  td_over_late_weight: 3.0     # then pessimistic (the 0.25 expectile) once the bias stops:
  td_over_late_start: 700000   # a catch is valued by its failures, the sure ones kept
