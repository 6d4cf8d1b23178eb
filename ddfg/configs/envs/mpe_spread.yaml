# MPE simple_spread (package mpe2, simple_spread_v3): N agents cover N landmarks, discrete
# actions; each agent's reward is the global cover term plus its collision term (mean = team).
env:
  name: mpe_spread
  n_agents: 3                # N (agents and landmarks)
  max_steps: 25              # max_cycles (the MPE default)
  kwargs: {local_ratio: 0.5} # more simple_spread_v3.parallel_env arguments
