# DCG's original predator-prey: 2 catchers, 4-neighbourhood, 8 agents, 8 prey.
env:
  name: pp
  n_agents: 8
  n_prey: 8
  n_catchers: 2
  capture_neighbourhood: 4
  catch_neighbourhood: 4
