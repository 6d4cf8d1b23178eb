# Multi-robot warehouse (rware), tiny layout, 2 robots, request queue = agents (medium);
# individual delivery rewards summed to the team reward.
env:
  name: rware
  n_agents: 2
  max_steps: 500             # max_steps (rware's; a time-out: a truncation)
  kwargs:
    size: tiny               # tiny | small | medium | large
    difficulty: medium       # easy (queue 2N) | medium (N) | hard (N/2)
    adapter: {team_reward: sum}
replay:
  q_episodes: 1000           # float observations: 5,000 episodes would take several GB
