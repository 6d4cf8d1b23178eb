# The learned graph policy that beats the uniform graph on HO-Predator-Prey (p = -1, r = 0,
# the sparse budget of 6 factors): each factor draws 3 distinct agents, the graph policy
# reads each agent's position from the state and its PPO update pays a factor for what it
# changes in the greedy joint action (the marginal advantage). Over 4 seeds (1-4) at 1M env
# steps, last 5%: 34.0 ± 1.4, against 30.2 ± 1.9 for the uniform graph on the same 6
# factors (algo.graph_policy=random) and the paper's 32.7 ± 11.6 with 25 (experiments/log.md
# §4.17-4.18, "marginal advantage with positions").
#   ddfg train --config deploy/configs/recipes/learned-graph.yaml run.seed=K
# (the result's budget: add run.total_env_steps=1000000)
env:
  state_positions: true        # each agent's row and column one-hot in the state
algo:
  n_factors: 6
  graph_draws: distinct        # every factor exactly Dmax = 3 agents
  graph_policy: learned
  lr_graph: 0.0001
  graph_advantage: marginal    # Q_tot of the greedy choice with the factor minus without it
  # the settings its runs had (the default DDFG's before 2026-12-24): CP rank 1, the
  # optimistic loss annealed to the MSE over 300k-1M, no action bias, replay 5000, 4 updates
  cp_rank: 1
  td_over_weight: 0.1
  td_over_weight_finish: 1.0
  explore_bias_std: 0.0
replay:
  q_episodes: 5000
  updates_per_round: 4
