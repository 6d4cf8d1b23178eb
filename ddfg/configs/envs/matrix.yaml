# One-step cooperative matrix game with relative overgeneralisation (tests, baselines table).
env:
  name: matrix
  n_agents: 3
  max_steps: 1
  kwargs: {n_actions: 2, optimum: 5.0, cost: 10.0, safe: 0.0}
