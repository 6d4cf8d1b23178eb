# PettingZoo SISL pursuit (pettingzoo[sisl] pursuit_v5): 8 pursuers chase 30 evaders on a
# 16x16 grid, 7x7 views, an evader is caught by 2 pursuers; shared reward (the adapter's mean).
env:
  name: pursuit
  n_agents: 8                # n_pursuers
  max_steps: 100             # max_cycles (pursuit's own default is 500)
  kwargs: {}                 # more pursuit_v5.parallel_env arguments, e.g. {n_evaders: 30}
replay:
  q_episodes: 1000           # float observations: 5,000 episodes would take several GB
