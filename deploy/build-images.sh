#!/usr/bin/env bash
# The offline path: build the images docker-compose.yml runs (with deploy/compose-offline.yml),
# with no image registry and no CUDA download:
#   1. the stand-in Debian bookworm base (deploy/build-base.sh) when it is missing;
#   2. deploy/wheelhouse/: the project's dependencies (from pyproject.toml, with the extras in
#      $EXTRAS, default ray: the cluster stack runs run.mode=ray) as cp311 wheels,
#      torch==2.13.0 resolving to the CPU build on this machine's disk; refused if any
#      CUDA wheel (nvidia-*) was resolved;
#   3. ddfg:latest from deploy/Dockerfile with DEPS=wheelhouse, `--network none` and a context
#      of only the files it copies (no .venv, runs/, .git), installed with pip --no-index;
#   4. ddfg-prometheus:bookworm from deploy/prometheus/Dockerfile (Debian's prometheus).
#
#   deploy/build-images.sh [--no-prometheus]
#   deploy/build-images.sh --print-context   # the paths step 3 sends, one a line; builds nothing
# Env: DDFG_IMAGE, PROMETHEUS_IMAGE, BASE_IMAGE, PY (the python whose pip downloads), DOCKER,
# EXTRAS (pyproject extras the image carries; default ray).
set -euo pipefail
cd "$(dirname "$0")/.."

DDFG_IMAGE=${DDFG_IMAGE:-ddfg:latest}
PROMETHEUS_IMAGE=${PROMETHEUS_IMAGE:-ddfg-prometheus:bookworm}
export BASE_IMAGE=${BASE_IMAGE:-ddfg-base:bookworm}
DOCKER=${DOCKER:-docker}
WHEELHOUSE=deploy/wheelhouse
PY=${PY:-python3}
# pyproject extras installed into the image too: ray for run.mode=ray (deploy/cluster/)
EXTRAS=${EXTRAS:-ray}
PROMETHEUS=1
[[ "${1:-}" == "--no-prometheus" ]] && PROMETHEUS=0

# The build context of step 3: every path deploy/Dockerfile copies, nothing else (no .venv,
# runs/, .git). tests/test_deploy_images.py checks it against the Dockerfile's COPY lines.
context=(pyproject.toml ddfg protocol actors learner launch deploy/Dockerfile
         "$WHEELHOUSE")
[[ -f README.md ]] && context+=(README.md)
if [[ "${1:-}" == "--print-context" ]]; then
    printf '%s\n' "${context[@]}"
    exit 0
fi

log() { printf '[build-images] %s\n' "$*" >&2; }
secs() { echo $(( $(date +%s) - $1 ))s; }

# 1. base
deploy/build-base.sh

# 2. wheelhouse
t0=$(date +%s)
mkdir -p "$WHEELHOUSE"
req=$("$PY" - "$EXTRAS" <<'EOF'
import sys, tomllib
with open("pyproject.toml", "rb") as f:
    project = tomllib.load(f)["project"]
deps = project["dependencies"]
for extra in sys.argv[1].split():  # the extras the image carries (ray: run.mode=ray)
    deps += project["optional-dependencies"][extra]
# setuptools: the image installs the project editable without build isolation
print("\n".join(deps + ["setuptools>=64"]))
EOF
)
arch=$(uname -m)
stamp="$(printf '%s\n' "$req" | sha256sum | cut -c1-16)-$arch"
if [[ -f $WHEELHOUSE/.stamp && "$(cat "$WHEELHOUSE/.stamp")" == "$stamp" ]]; then
    log "wheelhouse up to date ($(ls "$WHEELHOUSE"/*.whl | wc -l) wheels)"
else
    log "pip download into $WHEELHOUSE (cp311, $arch; torch==2.13.0 = the local CPU build)"
    rm -f "$WHEELHOUSE"/*.whl
    printf '%s\n' "$req" >"$WHEELHOUSE/requirements.txt"
    "$PY" -m pip download -q --disable-pip-version-check -d "$WHEELHOUSE" \
        --only-binary=:all: --python-version 3.11 --implementation cp --abi cp311 \
        --platform "manylinux_2_28_$arch" --platform "manylinux_2_17_$arch" \
        --platform "manylinux2014_$arch" \
        -r "$WHEELHOUSE/requirements.txt" 2> >(grep -v "is neither a file nor a directory" >&2)
    if ls "$WHEELHOUSE" | grep -qiE '^nvidia|^triton'; then
        log "refusing: CUDA wheels were resolved into $WHEELHOUSE:"
        ls "$WHEELHOUSE" | grep -iE '^nvidia|^triton' >&2
        exit 1
    fi
    echo "$stamp" >"$WHEELHOUSE/.stamp"
    log "wheelhouse: $(ls "$WHEELHOUSE"/*.whl | wc -l) wheels, $(du -sh "$WHEELHOUSE" | cut -f1) in $(secs "$t0")"
fi
log "torch wheel: $(cd "$WHEELHOUSE" && ls torch-*.whl)"

# 3. the ddfg image: send only what the Dockerfile copies
t0=$(date +%s)
log "docker build $DDFG_IMAGE (--network none; context: ${context[*]})"
build_log=${TMPDIR:-/tmp}/ddfg-image-build.log
if ! tar -c --exclude=__pycache__ --exclude='*.pyc' "${context[@]}" \
    | $DOCKER build --network none -f deploy/Dockerfile \
        --build-arg BASE_IMAGE="$BASE_IMAGE" --build-arg DEPS=wheelhouse \
        --build-arg WHEELHOUSE="$WHEELHOUSE" -t "$DDFG_IMAGE" - >"$build_log" 2>&1; then
    tail -n 40 "$build_log" >&2
    log "docker build $DDFG_IMAGE failed (full log: $build_log)"
    exit 1
fi
grep -E "^numba (cache warmed|warm-up failed)" "$build_log" | sed 's/^/[build-images] /' >&2 || true
log "$DDFG_IMAGE built in $(secs "$t0"): $($DOCKER image inspect -f '{{.Size}}' "$DDFG_IMAGE" \
    | awk '{printf "%.0f MB", $1/1e6}')"

# 4. prometheus from Debian's package (its apt-get needs the Debian mirror; cached after)
if [[ $PROMETHEUS == 1 ]]; then
    t0=$(date +%s)
    if ! $DOCKER build --build-arg BASE_IMAGE="$BASE_IMAGE" -t "$PROMETHEUS_IMAGE" \
        deploy/prometheus >"$build_log" 2>&1; then
        tail -n 40 "$build_log" >&2
        log "docker build $PROMETHEUS_IMAGE failed (full log: $build_log)"
        exit 1
    fi
    log "$PROMETHEUS_IMAGE built in $(secs "$t0")"
fi
