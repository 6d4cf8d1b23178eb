# The docker-compose stack's config file (docker-compose.yml passes it as --config to the
# learner and every actor; DDFG_CONFIG=FILE picks another, e.g. compose-smoke.yaml).
# It layers over default.yaml (the paper's HO-Predator-Prey DDFG settings). The compose file
# itself gives run.id, run.dir, transport.* and metrics.port as key=value overrides.
run:
  progress: false            # no progress bar in container logs
