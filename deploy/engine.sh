# Sourced by deploy/compose-test.sh and deploy/cluster/cluster-test.sh: find or start the
# container engine. The caller defines log and fail.
#   ensure_engine NAME   installs Debian's docker.io / docker-compose when missing (root
#                        only), starts dockerd when none answers (its log in
#                        /tmp/ddfg-NAME-dockerd.log; exit 1 with its last lines if it cannot
#                        start); sets COMPOSE (the compose command) and DOCKERD_PID
#   stop_dockerd         stops the dockerd ensure_engine started (KEEP_DOCKERD=1 keeps it)

ensure_engine() {
    local name=$1 pkgs=()
    docker info >/dev/null 2>&1 || command -v dockerd >/dev/null 2>&1 || pkgs+=(docker.io)
    docker compose version >/dev/null 2>&1 || command -v docker-compose >/dev/null 2>&1 \
        || pkgs+=(docker-compose)
    if (( ${#pkgs[@]} )); then
        [[ $(id -u) == 0 ]] || fail "docker is missing and installing ${pkgs[*]} needs root"
        log "apt-get install ${pkgs[*]}"
        { apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q "${pkgs[@]}"; } \
            >"/tmp/ddfg-$name-apt.log" 2>&1 \
            || { tail -n 20 "/tmp/ddfg-$name-apt.log"; fail "apt-get install ${pkgs[*]} failed"; }
    fi
    DOCKERD_PID=
    if ! docker info >/dev/null 2>&1; then
        local dlog=/tmp/ddfg-$name-dockerd.log
        log "no docker daemon answers: starting dockerd (log: $dlog)"
        setsid dockerd >"$dlog" 2>&1 </dev/null &
        DOCKERD_PID=$!
        for _ in $(seq 60); do
            docker info >/dev/null 2>&1 && break
            kill -0 "$DOCKERD_PID" 2>/dev/null || break
            sleep 1
        done
        if ! docker info >/dev/null 2>&1; then
            echo "$name: dockerd cannot start on this machine; its last log lines:"
            tail -n 15 "$dlog" | sed 's/^/    /'
            kill "$DOCKERD_PID" 2>/dev/null || true
            exit 1
        fi
    fi
    if docker compose version >/dev/null 2>&1; then COMPOSE=(docker compose)
    else COMPOSE=(docker-compose); fi
    log "engine: docker $(docker version -f '{{.Server.Version}}' 2>/dev/null);" \
        "compose: ${COMPOSE[*]} $("${COMPOSE[@]}" version --short 2>/dev/null || echo '?')"
}

stop_dockerd() {
    if [[ -n ${DOCKERD_PID:-} && -z ${KEEP_DOCKERD:-} ]]; then
        kill "$DOCKERD_PID" 2>/dev/null || true
        for _ in $(seq 20); do kill -0 "$DOCKERD_PID" 2>/dev/null || break; sleep 1; done
        log "stopped the dockerd this test started (KEEP_DOCKERD=1 keeps it)"
    fi
}
