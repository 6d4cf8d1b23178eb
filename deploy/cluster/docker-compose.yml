# A real multi-node Ray cluster on one Docker host: a head container (Ray's head node and the
# learner: `ddfg train run.mode=ray`, the Ray driver) and two worker containers (Ray worker
# nodes, the actors' nodes), on a network of their own. The actors are Ray actors placed by
# a custom resource: only the workers offer `ddfg_actor_node` (ray start --resources) and
# every actor asks for one (run.actor_resources); episodes and weights go over Zenoh from the
# workers to the learner listening on head:7447. Ray itself (GCS, raylets) talks on the same
# network. docs/deploy.md, "A multi-node Ray cluster".
#
#   deploy/build-images.sh --no-prometheus      # ddfg:latest with ray (the offline path)
#   export RAY_AUTH_TOKEN=$(python3 -c 'import secrets; print(secrets.token_hex(16))')
#   docker-compose -f deploy/cluster/docker-compose.yml up -d --no-build
#   docker-compose -f deploy/cluster/docker-compose.yml exec head ddfg-metrics   # (see below)
#   make cluster-test                           # bounded test: loses a worker, the learner
#
# Environment: RAY_AUTH_TOKEN (required: Ray's token auth, the same on every node),
# RUN_ID (cluster), ACTORS (2), ACTOR_RESOURCE (ddfg_actor_node), DDFG_CONFIG
# (/cluster/cluster-smoke.yaml), DDFG_OVERRIDES (more key=value for ddfg train),
# WORKER_CPUS (= ACTORS: one worker can hold every actor), DDFG_IMAGE.
# The network is internal (no route off the host) and no port is published: read the
# learner's metrics inside the head (`docker exec <head> python -c ...`, as the test does).

x-node: &node
  image: ${DDFG_IMAGE:-ddfg:latest}
  init: true
  networks: [cluster]
  # Ray's object store lives in /dev/shm (nothing of ours travels through it: Zenoh carries
  # the data); Docker's 64 MB default is below Ray's minimum
  shm_size: 256m
  volumes:
    - ./:/cluster:ro              # head.sh, worker.sh, cluster-smoke.yaml
  entrypoint: ["bash"]
  logging:
    driver: json-file
    options: {max-size: "10m", max-file: "3"}
  environment: &env
    RAY_AUTH_TOKEN: ${RAY_AUTH_TOKEN:?set RAY_AUTH_TOKEN (any secret, the same on every node)}
    RAY_USAGE_STATS_ENABLED: "0"
    RAY_worker_niceness: "0"      # actors at the learner's priority (Ray's default: 15)
    ACTORS: ${ACTORS:-2}
    ACTOR_RESOURCE: ${ACTOR_RESOURCE:-ddfg_actor_node}

services:
  head:
    <<: *node
    hostname: head
    # Ray's head (it offers CPUs but no ACTOR_RESOURCE, so no actor lands here), then the
    # learner, restarted with --resume when it dies by a signal (head.sh)
    command: ["/cluster/head.sh"]
    environment:
      <<: *env
      RUN_ID: ${RUN_ID:-cluster}
      DDFG_CONFIG: ${DDFG_CONFIG:-/cluster/cluster-smoke.yaml}
      DDFG_OVERRIDES: ${DDFG_OVERRIDES:-}
      HEAD_CPUS: ${HEAD_CPUS:-2}
      # a lost node is declared dead after ~5 missed health checks, 2 s apart (Ray's
      # defaults: 3 s, 10 s timeout); its actors are then restarted elsewhere
      RAY_health_check_period_ms: "2000"
      RAY_health_check_timeout_ms: "4000"
      RAY_health_check_failure_threshold: "5"
    volumes:
      - ./:/cluster:ro
      - runs:/runs                # the run dir: checkpoints and the on-disk replay
    stop_grace_period: 60s

  worker1:
    <<: *node
    hostname: worker1
    command: ["/cluster/worker.sh"]
    environment:
      <<: *env
      WORKER_CPUS: ${WORKER_CPUS:-}
    depends_on: [head]

  worker2:
    <<: *node
    hostname: worker2
    command: ["/cluster/worker.sh"]
    environment:
      <<: *env
      WORKER_CPUS: ${WORKER_CPUS:-}
    depends_on: [head]

networks:
  cluster:
    internal: true

volumes:
  runs:
