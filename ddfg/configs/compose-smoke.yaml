# Tiny settings for `make compose-test` (deploy/compose-test.sh): a 5x5 HO-Predator-Prey
# with 3 agents and 2 prey, 20-step episodes, so a learner and 2 actors on a shared 2-core
# machine show episodes, updates, weight versions and an evaluation within a minute or two.
run:
  progress: false
  envs_per_actor: 2
env:
  grid_size: 5
  n_agents: 3
  n_prey: 2
  max_steps: 20
algo:
  n_factors: 2
eval:
  every_env_steps: 200
  episodes: 2
checkpoint:
  every_s: 10
