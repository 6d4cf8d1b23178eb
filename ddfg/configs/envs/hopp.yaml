# HO-Predator-Prey, the paper's (ddfg/envs/hopp.py: HOPPRules; the batch env
# ddfg/envs/batch_hopp.py runs the same rules). env.kwargs may override any of them too.
env:
  name: hopp
  grid_size: 10
  n_agents: 9
  n_prey: 6
  n_catchers: 3              # agents a capture needs
  penalty: -1.0              # p: per prey with 1..n_catchers-1 catchers
  time_penalty: 0.0          # r: per step
  max_steps: 200
  obs_radius: 2
  capture_neighbourhood: 8   # 8 (with diagonals) | 4
  catch_neighbourhood: 8     # 8 | 4: where a prey makes catch available
  mask_occupied: true        # false: only walls are masked (moves into agents/prey just fail)
  invalid_action: stay       # stay | raise: what an unavailable action does
  state_positions: false     # true: the state also says who stands where (the graph policy reads it)
