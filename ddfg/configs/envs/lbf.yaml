# Level-based foraging (lbforaging), forced cooperation: every food needs all adjacent agents'
# levels, so foods are loaded together. 8x8, 3 agents, 2 foods, full sight; the agents'
# reward shares are summed to the team reward (1.0 per episode when every food is loaded).
env:
  name: lbf
  n_agents: 3                # players
  max_steps: 50              # max_episode_steps (time-out: a truncation)
  kwargs:                    # ForagingEnv arguments
    field_size: [8, 8]
    max_num_food: 2
    sight: 8
    force_coop: true
    adapter: {team_reward: sum}
