# DDFG service image: one image for every role, entry point `ddfg`
# (ddfg router | ddfg learner | ddfg actor | ddfg train | ddfg eval | ...).
#
# Two ways to get the Python dependencies, picked by build arguments (docs/deploy.md, "Images"):
#
# - DEPS=index (the default, what `docker compose up` builds anywhere with Docker and
#   internet): the public python:3.11-slim-bookworm base, torch from PyTorch's own CPU wheel
#   index (never a CUDA build), everything else from PyPI, pinned as in pyproject.toml (the
#   list, with the extras in EXTRAS (default ray), is read from pyproject.toml while
#   building, so the two cannot drift apart).
# - DEPS=wheelhouse (offline, what deploy/build-images.sh and `make compose-test` build):
#   nothing is downloaded; the dependencies come from a local wheelhouse (deploy/wheelhouse,
#   made by build-images.sh) through `pip install --no-index --find-links`, on a Debian
#   bookworm base with python3 3.11 (a stand-in made by deploy/build-base.sh where no image
#   registry is reachable). The build context must then hold the wheelhouse
#   (build-images.sh sends it; .dockerignore keeps it out of a plain `docker build .`).
#
# Build (context = repository root):
#   docker compose build                                   # or: docker build -f deploy/Dockerfile -t ddfg:latest .
#   deploy/build-images.sh                                 # offline: wheelhouse + base + this image
#   docker build --build-arg DEPS=wheelhouse --build-arg WHEELHOUSE=deploy/wheelhouse \
#                --build-arg BASE_IMAGE=ddfg-base:bookworm ...
ARG BASE_IMAGE=python:3.11-slim-bookworm

# --- stage 1: the virtual environment -----------------------------------------------------
FROM ${BASE_IMAGE} AS deps
ARG DEPS=index
# PyTorch's CPU wheels (torch==X there resolves to X+cpu, with no nvidia-* wheels)
ARG TORCH_INDEX=https://download.pytorch.org/whl/cpu
# deploy/no-wheelhouse: a committed, empty stand-in, so that the COPY below works on every
# builder (the legacy one builds all stages) when no wheelhouse is in the context
ARG WHEELHOUSE=deploy/no-wheelhouse
# pyproject extras installed beside the dependencies (ray: run.mode=ray, deploy/cluster/);
# on the wheelhouse path, build-images.sh puts them in the wheelhouse's requirements.txt
ARG EXTRAS=ray
COPY pyproject.toml /src/pyproject.toml
COPY ${WHEELHOUSE}/ /wheelhouse/
RUN set -e; python3 -m venv /opt/venv; pip=/opt/venv/bin/pip; \
    case "$DEPS" in \
    index) \
      /opt/venv/bin/python -c "import sys, tomllib; p = tomllib.load(open('/src/pyproject.toml', 'rb'))['project']; d = p['dependencies'] + [r for e in sys.argv[1:] for r in p['optional-dependencies'][e]]; print('\n'.join(d + ['setuptools>=64']))" $EXTRAS >/tmp/requirements.txt; \
      torch=$(grep '^torch==' /tmp/requirements.txt); \
      $pip install --no-cache-dir --disable-pip-version-check -q --index-url "$TORCH_INDEX" "$torch"; \
      $pip install --no-cache-dir --disable-pip-version-check -q -r /tmp/requirements.txt ;; \
    wheelhouse) \
      [ -f /wheelhouse/requirements.txt ] || { \
        echo "DEPS=wheelhouse: no requirements.txt in the wheelhouse; run deploy/build-images.sh" >&2; exit 1; }; \
      $pip install --no-cache-dir --no-index --find-links /wheelhouse \
          --disable-pip-version-check -q -r /wheelhouse/requirements.txt ;; \
    *) echo "DEPS must be index or wheelhouse, got '$DEPS'" >&2; exit 1 ;; \
    esac; \
    /opt/venv/bin/python -c "import torch; assert '+cpu' in torch.__version__ or not torch.version.cuda, torch.__version__"; \
    case " $EXTRAS " in *" ray "*) /opt/venv/bin/python -c "import ray" ;; esac; \
    if /opt/venv/bin/pip list 2>/dev/null | grep -qiE '^(nvidia|triton)'; then \
      echo "refusing: CUDA packages were installed" >&2; exit 1; fi

# --- stage 2: the runtime image (no wheelhouse inside) ------------------------------------
FROM ${BASE_IMAGE}
RUN useradd --system --uid 10001 --user-group --create-home --home-dir /home/ddfg ddfg \
 && mkdir -p /runs && chown ddfg:ddfg /runs
COPY --from=deps /opt/venv /opt/venv
ENV PATH=/opt/venv/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin \
    PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    OMP_NUM_THREADS=1 \
    MPLBACKEND=Agg
WORKDIR /app
# The source tree as the repository lays it out, installed editable from /app; the YAML
# layers are package data (ddfg/configs), and deploy/configs links there as in a checkout,
# so `--config deploy/configs/...` names the same files inside a container.
COPY pyproject.toml README.m[d] /app/
COPY ddfg /app/ddfg
COPY protocol /app/protocol
COPY actors /app/actors
COPY learner /app/learner
COPY launch /app/launch
RUN mkdir -p /app/deploy && ln -s ../ddfg/configs /app/deploy/configs \
 && pip install --no-cache-dir --no-index --no-deps --no-build-isolation \
        --disable-pip-version-check -q -e /app \
 && python -m compileall -q /app/ddfg /app/protocol /app/actors /app/learner /app/launch \
 && ddfg --help >/dev/null
USER ddfg
# Warm numba's on-disk cache (~/.cache/numba) with a 200-step local run, so containers do not
# spend their first minute compiling the max-plus and env kernels (a miss, e.g. on another
# CPU, only means compiling at first use). WARM_NUMBA=0 skips it.
ARG WARM_NUMBA=1
RUN if [ "$WARM_NUMBA" = 1 ]; then \
      if ddfg train --config deploy/configs/compose-smoke.yaml run.mode=local \
           run.total_env_steps=200 run.dir=/tmp/warm run.progress=false >/tmp/warm.log 2>&1; \
      then echo "numba cache warmed ($(du -sh "$HOME/.cache/numba" | cut -f1))"; \
      else tail -n 5 /tmp/warm.log; echo "numba warm-up failed: kernels compile at first use"; fi; \
      rm -rf /tmp/warm /tmp/warm.log; \
    fi
# /runs: mount a volume there (docker-compose.yml does, for the learner); no VOLUME line, so
# router and actor containers get no anonymous volumes.
# An explicit stop signal: with one set, `docker kill -s SIGUSR1` (a crash-like death)
# leaves the restart policy in place; plain `docker kill` (SIGKILL) is a manual stop.
STOPSIGNAL SIGTERM
EXPOSE 7447 9100
ENTRYPOINT ["ddfg"]
CMD ["--help"]
