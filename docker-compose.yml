# DDFG as a compose stack: a Zenoh router, one learner, N actors, Prometheus, and Grafana
# (optional profile). One image, ddfg:latest (deploy/Dockerfile), runs every ddfg role.
#
#   docker compose up -d                    # builds ddfg:latest (python:3.11-slim, CPU torch
#                                           # from PyTorch's index, PyPI), pulls prometheus
#   ACTORS=4 docker compose up -d           # or: docker compose up -d --scale actor=4
#   docker compose --profile grafana up -d  # with Grafana
#   # offline (no registry): images from deploy/build-images.sh, then
#   COMPOSE_FILE=docker-compose.yml:deploy/compose-offline.yml docker compose up -d
#   make compose-test                       # bounded smoke test, through the offline path
#
# Environment: RUN_ID (compose), ACTORS (2), DDFG_CONFIG (deploy/configs/compose.yaml, a
# path inside the image), ZENOH_USER / ZENOH_PASSWORD (empty: no auth; the router side is
# deploy/compose-auth.yml), DDFG_IMAGE, PROMETHEUS_IMAGE, GRAFANA_IMAGE, PROMETHEUS_CONFIG,
# ROUTER_BIND / ROUTER_PORT (127.0.0.1 / 7447), PROMETHEUS_BIND / PROMETHEUS_PORT
# (127.0.0.1 / 9090), GRAFANA_BIND / GRAFANA_PORT (127.0.0.1 / 3000).
# Published ports bind to loopback unless the *_BIND variables say otherwise.
# With Compose v1 write docker-compose for docker compose.

x-ddfg: &ddfg
  image: ${DDFG_IMAGE:-ddfg:latest}
  init: true
  networks: [ddfg]
  logging:
    driver: json-file
    options: {max-size: "10m", max-file: "3"}
  # the Zenoh password reaches learner and actors through the environment, not argv
  environment:
    DDFG_TRANSPORT_PASSWORD: ${ZENOH_PASSWORD:-}

services:
  router:
    <<: *ddfg
    # Built once here; learner and actor run the same image.
    build:
      context: .
      dockerfile: deploy/Dockerfile
    command: ["router", "--listen", "tcp/0.0.0.0:7447"]
    ports:
      - "${ROUTER_BIND:-127.0.0.1}:${ROUTER_PORT:-7447}:7447"
    restart: unless-stopped

  learner:
    <<: *ddfg
    # Connects to the router (listens nowhere itself); resumes the run in /runs/$RUN_ID
    # from its checkpoint after a restart, starts it when the directory is empty.
    command: >-
      learner --auto-resume --config ${DDFG_CONFIG:-deploy/configs/compose.yaml}
      run.id=${RUN_ID:-compose} run.dir=/runs/${RUN_ID:-compose}
      transport.listen=null transport.connect=tcp/router:7447 metrics.port=9100
      transport.user=${ZENOH_USER:-}
    volumes:
      - runs:/runs
    depends_on: [router]
    # on-failure: a crash or kill restarts it (and it resumes); a finished run stays done.
    restart: on-failure
    stop_grace_period: 60s
    healthcheck:
      test: ["CMD", "python", "-c",
             "import urllib.request; urllib.request.urlopen('http://127.0.0.1:9100/metrics', timeout=3)"]
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 120s

  actor:
    <<: *ddfg
    # actor.id comes from the container's hostname, stable across its restarts.
    command: >-
      actor --config ${DDFG_CONFIG:-deploy/configs/compose.yaml}
      run.id=${RUN_ID:-compose} transport.connect=tcp/router:7447
      transport.user=${ZENOH_USER:-}
    depends_on: [router, learner]
    deploy:
      replicas: ${ACTORS:-2}
    # on-failure: a crashed or killed actor comes back (same container, same actor.id);
    # one the learner told to stop (run finished) exits 0 and stays down.
    restart: on-failure

  prometheus:
    # the public image; deploy/compose-offline.yml swaps in one built from Debian's package
    image: ${PROMETHEUS_IMAGE:-prom/prometheus:v2.53.0}
    networks: [ddfg]
    volumes:
      - ${PROMETHEUS_CONFIG:-./deploy/prometheus.yml}:/etc/prometheus/prometheus.yml:ro
      - prometheus-data:/prometheus
    ports:
      - "${PROMETHEUS_BIND:-127.0.0.1}:${PROMETHEUS_PORT:-9090}:9090"
    depends_on: [learner]
    restart: unless-stopped

  grafana:
    # Optional (`--profile grafana`): the public image, provisioned datasource + dashboard.
    # Not in Debian, so the offline path has none unless GRAFANA_IMAGE names a local one.
    image: ${GRAFANA_IMAGE:-grafana/grafana-oss:10.4.2}
    profiles: [grafana]
    networks: [ddfg]
    environment:
      GF_AUTH_ANONYMOUS_ENABLED: "true"
      GF_AUTH_ANONYMOUS_ORG_ROLE: Viewer
      GF_DASHBOARDS_DEFAULT_HOME_DASHBOARD_PATH: /var/lib/grafana/dashboards/ddfg.json
      GF_ANALYTICS_REPORTING_ENABLED: "false"
      GF_ANALYTICS_CHECK_FOR_UPDATES: "false"
    volumes:
      - ./deploy/grafana/provisioning:/etc/grafana/provisioning:ro
      - ./deploy/grafana/dashboards:/var/lib/grafana/dashboards:ro
      - grafana-data:/var/lib/grafana
    ports:
      - "${GRAFANA_BIND:-127.0.0.1}:${GRAFANA_PORT:-3000}:3000"
    depends_on: [prometheus]
    restart: unless-stopped

networks:
  ddfg: {}

volumes:
  runs: {}             # /runs/<RUN_ID>/{config.yaml,metrics.jsonl,checkpoints/latest.pt}
  prometheus-data: {}
  grafana-data: {}
