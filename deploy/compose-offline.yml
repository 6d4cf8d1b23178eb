# The offline path (no image registry, no package index): the images come from
# deploy/build-images.sh (a stand-in Debian bookworm base, the dependencies from the local
# wheelhouse, Prometheus from Debian's package), and compose only runs them.
#
#   deploy/build-images.sh
#   COMPOSE_FILE=docker-compose.yml:deploy/compose-offline.yml docker compose up -d --no-build
#   # or: docker compose -f docker-compose.yml -f deploy/compose-offline.yml up -d --no-build
#
# `make compose-test` runs the stack this way. Paths are relative to the repository root
# (the directory of the first compose file).
services:
  # ddfg:latest is never built by compose on this path: build-images.sh builds it
  # (DEPS=wheelhouse, a context with the wheelhouse, which .dockerignore keeps out of the
  # plain compose build); up --no-build then runs it.
  prometheus:
    image: ${PROMETHEUS_IMAGE:-ddfg-prometheus:bookworm}
    build:
      context: deploy/prometheus
      args:
        BASE_IMAGE: ${BASE_IMAGE:-ddfg-base:bookworm}
