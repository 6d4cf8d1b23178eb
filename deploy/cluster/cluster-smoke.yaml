# Tiny settings for `make cluster-test` (deploy/cluster/cluster-test.sh), as
# deploy/configs/compose-smoke.yaml: a 5x5 HO-Predator-Prey with 3 agents and 2 prey,
# 20-step episodes, so a learner and 2 actors on a shared 2-core machine show episodes,
# updates and weight versions within a minute or two. head.sh adds the cluster's keys
# (run.mode=ray, run.actor_resources, transport.listen/connect, metrics.port, run.dir).
run:
  progress: false
  envs_per_actor: 2
  total_env_steps: 100000000   # the test ends the run, not the budget
env:
  grid_size: 5
  n_agents: 3
  n_prey: 2
  max_steps: 20
algo:
  n_factors: 2
eval:
  every_env_steps: 2000
  episodes: 2
checkpoint:
  every_s: 10
