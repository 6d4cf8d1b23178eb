# Where coordination structure matters: 9 agents in 3 hidden teams of 3, one step. A team
# whose 3 agents all pick action 0 earns +5, one where only some do pays -10 per such agent,
# a team that stays away (action 1) earns 0: the best joint action pays 15, the safe one 0.
# Only a factor over a team's exact 3 agents represents its payoff; the uniform graph's 25
# random triples hold a given team's about a quarter of the time (experiments/log.md §4.5).
#   ddfg train --config experiments/configs/teams.yaml algo.graph_policy=learned   (repo root)
run:
  mode: local
  total_env_steps: 40000
  envs_per_actor: 16
env:
  name: matrix
  n_agents: 9
  max_steps: 1
  kwargs:
    n_actions: 2
    optimum: 5.0
    cost: 10.0
    safe: 0.0
    teams: [[0, 1, 2], [3, 4, 5], [6, 7, 8]]
algo:
  epsilon_anneal_steps: 10000
  graph_draws: distinct      # every factor a triple: the question is whom it groups
  # the default's settings when it ran (before 2026-12-24; experiments/configs/rank1-optimistic.yaml)
  cp_rank: 1
  td_over_weight: 0.1
  td_over_weight_finish: 1.0
  explore_bias_std: 0.0
replay:                      # one-step episodes: fewer, larger updates than HO-PP's
  q_episodes: 2000
  batch_episodes: 32
  graph_episodes: 32
  update_every_episodes: 16
  updates_per_round: 2
eval:
  every_env_steps: 1000
  episodes: 32
  factor_fraction: null      # its runs evaluated on training's M (default since 12-25: C(N, 3))
