#!/usr/bin/env bash
# make compose-test: a bounded smoke test of docker-compose.yml on this machine.
#
#  1. installs Debian's docker.io / docker-compose when missing; starts dockerd when none
#     answers (if it cannot start, says exactly that and exits non-zero);
#  2. builds the images through the offline path (deploy/build-images.sh: stand-in base,
#     local wheelhouse with the CPU torch, `docker build --network none`, Prometheus from
#     Debian's package) and runs them with deploy/compose-offline.yml;
#  3. brings the stack up (router, learner, $ACTORS actors, prometheus) with the tiny
#     deploy/configs/compose-smoke.yaml, as its own compose project, ports on 127.0.0.1;
#  4. checks through Prometheus' HTTP API: the learner is scraped, >= ACTORS actors alive,
#     episodes rising (per actor too where ddfg_actor_episodes_total{actor} exists), the
#     weights version advancing;
#  5. kills one actor container with `docker kill -s SIGUSR1` (the actor dies at once, as in
#     a crash; plain `docker kill` = SIGKILL counts as a manual stop, which Docker never
#     restarts) and sees the restart policy (on-failure) bring it back and
#     ddfg_actors_alive dip and recover;
#  6. scales to ACTORS+1 with `up --scale actor=N` and sees that many actors alive;
#  7. kills the learner the same way: Docker restarts it, it resumes from its checkpoint
#     (weights_version continues from > 0 and rises), the actors carry on;
#  8. restarts the learner by hand (`restart learner`, SIGTERM): it checkpoints and tells the
#     actors "interrupted"; they keep running in their containers and go on with it;
#  9. always tears the project down (`down -v`, trap), whatever happened.
# All traffic stays on the compose network and loopback. Bounded: COMPOSE_TEST_LIMIT_S
# (default 840 s) for the whole run, builds included.
set -euo pipefail
cd "$(dirname "$0")/.."

T0=$(date +%s)
LIMIT_S=${COMPOSE_TEST_LIMIT_S:-840}
ACTORS=${ACTORS:-2}
UP_S=${COMPOSE_TEST_UP_S:-300}          # stack up -> all checks of step 4
RECOVER_S=${COMPOSE_TEST_RECOVER_S:-180} # kill -> actor back and alive again

exec 3>&1 4>&2   # the test's own output, whatever a signal interrupts (traps write here)
log() { printf '[compose-test %4ss] %s\n' "$(( $(date +%s) - T0 ))" "$*" >&3; }
fail() { log "FAIL: $*"; exit 1; }
left() { echo $(( LIMIT_S - ($(date +%s) - T0) )); }
bounded() { (( $(left) > 0 )) || fail "time limit of ${LIMIT_S}s reached"; }

# --- 1. engine (deploy/engine.sh) --------------------------------------------------------
. deploy/engine.sh
ensure_engine compose-test
trap stop_dockerd EXIT

# --- 2. images -----------------------------------------------------------------------------
tb=$(date +%s)
timeout "$(left)" deploy/build-images.sh || fail "building the images failed or timed out"
BUILD_S=$(( $(date +%s) - tb ))
log "images ready in ${BUILD_S}s"
bounded

# --- 3. the stack --------------------------------------------------------------------------
free_port() { python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }
export COMPOSE_PROJECT_NAME=ddfgsmoke$$
# the offline path: images from build-images.sh, Prometheus from Debian's package
export COMPOSE_FILE=docker-compose.yml:deploy/compose-offline.yml
export RUN_ID=smoke-$(date +%Y%m%d-%H%M%S)
export DDFG_CONFIG=deploy/configs/compose-smoke.yaml
export PROMETHEUS_CONFIG=./deploy/prometheus-smoke.yml
export ACTORS
export ROUTER_BIND=127.0.0.1 PROMETHEUS_BIND=127.0.0.1 GRAFANA_BIND=127.0.0.1
export ROUTER_PORT=$(free_port) PROMETHEUS_PORT=$(free_port)
PROM=http://127.0.0.1:$PROMETHEUS_PORT
compose() { "${COMPOSE[@]}" "$@"; }

RESULT=FAIL
teardown() {
    local rc=$?
    trap - EXIT INT TERM
    exec 1>&3 2>&4
    if [[ $RESULT != PASS ]]; then
        log "state at failure:"
        compose ps 2>&1 | sed 's/^/    /' || true
        compose logs --no-color --tail=25 router learner actor 2>&1 | sed 's/^/    /' || true
    fi
    log "teardown: ${COMPOSE[*]} down -v"
    compose down -v --remove-orphans -t 10 >/tmp/ddfg-compose-test-down.log 2>&1 \
        || tail -n 5 /tmp/ddfg-compose-test-down.log
    local left_over
    left_over=$(docker ps -aq --filter "label=com.docker.compose.project=$COMPOSE_PROJECT_NAME" | wc -l)
    left_vol=$(docker volume ls -q --filter "label=com.docker.compose.project=$COMPOSE_PROJECT_NAME" | wc -l)
    log "teardown done ($left_over containers, $left_vol volumes of $COMPOSE_PROJECT_NAME left)"
    stop_dockerd
    log "compose-test: $RESULT in $(( $(date +%s) - T0 ))s (images ${BUILD_S}s)"
    [[ $RESULT == PASS ]] && exit 0
    exit $(( rc == 0 ? 1 : rc ))
}
trap teardown EXIT
trap 'log "interrupted"; exit 130' INT TERM
trap 'log "FAIL: line $LINENO: $BASH_COMMAND exited $?"' ERR

log "up: project $COMPOSE_PROJECT_NAME, run.id $RUN_ID, $ACTORS actors (deploy.replicas)," \
    "config $DDFG_CONFIG, prometheus on $PROM"
tu=$(date +%s)
compose up -d --no-build >/tmp/ddfg-compose-test-up.log 2>&1 \
    || { sed 's/^/    /' /tmp/ddfg-compose-test-up.log; fail "${COMPOSE[*]} up failed"; }
n=$(compose ps -q actor | wc -l)
(( n == ACTORS )) || fail "$n actor containers running, wanted $ACTORS (deploy.replicas)"

# promq EXPR [time] -> the first sample's value ("" when none), or with "time" its timestamp
promq() {
    python3 - "$PROM" "$1" "${2:-value}" <<'EOF'
import json, sys, urllib.parse, urllib.request
base, expr, what = sys.argv[1:4]
try:
    with urllib.request.urlopen(f"{base}/api/v1/query?" + urllib.parse.urlencode({"query": expr}),
                                timeout=5) as r:
        res = json.load(r)["data"]["result"]
except Exception:
    res = []
if res:
    v = res[0]["value"] if "value" in res[0] else res[0]
    print(v[1] if what == "value" else v[0])
EOF
}
# promall EXPR LABEL -> "label=value ..." over all series
promall() {
    python3 - "$PROM" "$1" "$2" <<'EOF'
import json, sys, urllib.parse, urllib.request
base, expr, label = sys.argv[1:4]
with urllib.request.urlopen(f"{base}/api/v1/query?" + urllib.parse.urlencode({"query": expr}),
                            timeout=5) as r:
    res = json.load(r)["data"]["result"]
print(" ".join(f"{x['metric'].get(label, '?')}={x['value'][1]}" for x in res))
EOF
}
ge() { python3 -c 'import sys; a, b = sys.argv[1:]; sys.exit(0 if a and float(a) >= float(b) else 1)' "$1" "$2"; }
gt() { python3 -c 'import sys; a, b = sys.argv[1:]; sys.exit(0 if a and b and float(a) > float(b) else 1)' "$1" "$2"; }
learner_id() { compose ps -q learner; }
check_learner() {
    local st
    st=$(docker inspect -f '{{.State.Status}} restarts={{.RestartCount}} exit={{.State.ExitCode}}' "$(learner_id)")
    [[ $st == running* ]] || fail "the learner is not running ($st)"
    [[ $st == *"restarts=0"* ]] || log "note: learner restarted ($st)"
}

# --- 4. episodes from the actors, weights advancing ----------------------------------------
ver0= eps0= ok=0 last_print=0 per_actor="n/a (no ddfg_actor_episodes_total)"
deadline=$(( $(date +%s) + UP_S ))
while (( $(date +%s) < deadline )); do
    bounded
    sleep 3
    check_learner
    up=$(promq 'up{job="ddfg-learner"}')
    alive=$(promq 'ddfg_actors_alive')
    eps=$(promq 'ddfg_episodes_received_total')
    ver=$(promq 'ddfg_weights_version')
    [[ -z $ver0 && -n $ver ]] && ver0=$ver
    [[ -z $eps0 && -n $eps ]] && gt "$eps" 0 && eps0=$eps
    actors_ok=1
    if [[ -n $(promq 'count(ddfg_actor_episodes_total)') ]]; then
        na=$(promq 'count(increase(ddfg_actor_episodes_total[1m]) > 0)')
        per_actor="${na:-0} actors with rising ddfg_actor_episodes_total"
        ge "${na:-0}" "$ACTORS" || actors_ok=0
    fi
    if (( $(date +%s) - last_print >= 15 )); then
        last_print=$(date +%s)
        log "up=${up:-?} actors_alive=${alive:-?} episodes=${eps:-?} weights_version=${ver:-?}"
    fi
    if [[ $up == 1 ]] && ge "$alive" "$ACTORS" && [[ -n $eps0 ]] && gt "$eps" "$eps0" \
        && gt "$ver" "$ver0" && (( actors_ok )); then
        ok=1
        break
    fi
done
(( ok )) || fail "within ${UP_S}s: up=${up:-?} actors_alive=${alive:-?} (want >= $ACTORS)" \
    "episodes=${eps:-?} (first ${eps0:-none}) weights_version=${ver:-?} (first ${ver0:-?}); $per_actor"
UP_TOOK=$(( $(date +%s) - tu ))
log "OK after ${UP_TOOK}s: actors_alive=$alive, episodes rising ($eps0 -> $eps)," \
    "weights_version advanced ($ver0 -> $ver); per actor: $per_actor"
for c in $(compose ps -q actor); do
    log "    actor container $(docker inspect -f '{{.Name}}' "$c" | tr -d /): host $(docker inspect -f '{{.Config.Hostname}}' "$c"), net $(docker stats --no-stream --format '{{.NetIO}}' "$c") (in / out)"
done

# --- 5. kill one actor; the restart policy brings it back ----------------------------------
mapfile -t actor_ids < <(compose ps -q actor)
victim=${actor_ids[0]}
vname=$(docker inspect -f '{{.Name}}' "$victim" | tr -d /)
rc0=$(docker inspect -f '{{.RestartCount}}' "$victim")
eps_kill=$(promq 'ddfg_episodes_received_total')
tk=$(date +%s)
log "docker kill -s SIGUSR1 $vname (restart policy $(docker inspect -f '{{.HostConfig.RestartPolicy.Name}}' "$victim"))"
docker kill -s SIGUSR1 "$victim" >/dev/null
restarted= t_back= dip=
deadline=$(( tk + RECOVER_S ))
while (( $(date +%s) < deadline )); do
    bounded
    sleep 1
    read -r rc running started < <(docker inspect -f '{{.RestartCount}} {{.State.Running}} {{.State.StartedAt}}' "$victim")
    if [[ -z $restarted ]] && (( rc > rc0 )) && [[ $running == true ]]; then
        restarted=$(date -d "$started" +%s)
        log "$vname restarted by Docker (RestartCount $rc0 -> $rc, $(( restarted - tk ))s after the kill)"
    fi
    # the dip: fewer than ACTORS alive at some scrape since the kill
    if [[ -z $dip ]]; then
        m=$(promq "min_over_time(ddfg_actors_alive[$(( $(date +%s) - tk + 1 ))s])")
        [[ -n $m ]] && ! ge "$m" "$ACTORS" && dip=$m && log "ddfg_actors_alive dipped to $m"
    fi
    if [[ -n $restarted && -n $dip ]]; then
        alive=$(promq 'ddfg_actors_alive')
        ts=$(promq 'ddfg_actors_alive' time)
        if ge "$alive" "$ACTORS" && gt "$ts" "$restarted"; then
            t_back=$(date +%s)
            break
        fi
    fi
done
[[ -n $restarted ]] || fail "the killed actor $vname was not restarted within ${RECOVER_S}s: $(docker inspect -f '{{.State.Status}} exit={{.State.ExitCode}} restarts={{.RestartCount}}' "$victim")"
[[ -n $dip ]] || fail "ddfg_actors_alive never dropped below $ACTORS after the kill"
[[ -n $t_back ]] || fail "ddfg_actors_alive did not recover to $ACTORS within ${RECOVER_S}s of the kill"
log "OK: actors_alive back to $alive $(( t_back - tk ))s after the kill"

# episodes keep arriving after the restart: from every actor, the restarted one included,
# where the learner exports ddfg_actor_episodes_total{actor}; else in total
after_ok=0
for _ in $(seq 45); do
    bounded
    sleep 2
    eps_now=$(promq 'ddfg_episodes_received_total')
    if [[ $per_actor == n/a* ]]; then
        gt "$eps_now" "$eps_kill" && { after_ok=1; break; }
    else
        w=$(( $(date +%s) - restarted ))
        na=$(promq "count(increase(ddfg_actor_episodes_total[${w}s]) > 0)")
        ge "${na:-0}" "$ACTORS" && { after_ok=1; break; }
    fi
done
(( after_ok )) || fail "episodes after the restart: total ${eps_kill} -> ${eps_now:-?}," \
    "actors with new episodes since the restart: ${na:-n/a} (want $ACTORS)"
if [[ $per_actor == n/a* ]]; then
    log "OK: episodes still arriving after the restart ($eps_kill -> $eps_now)"
else
    log "OK: all $na actors, the restarted one included, sent episodes since its restart" \
        "(per actor: $(promall 'ddfg_actor_episodes_total' actor))"
fi
check_learner

# --- 6. --scale overrides deploy.replicas --------------------------------------------------
want=$(( ACTORS + 1 ))
ts0=$(date +%s)
log "${COMPOSE[*]} up -d --scale actor=$want"
compose up -d --no-build --scale actor=$want >/tmp/ddfg-compose-test-up.log 2>&1 \
    || { sed 's/^/    /' /tmp/ddfg-compose-test-up.log; fail "up --scale actor=$want failed"; }
n=$(compose ps -q actor | wc -l)
(( n == want )) || fail "$n actor containers after --scale actor=$want"
scaled=0
while (( $(date +%s) - ts0 < ${COMPOSE_TEST_SCALE_S:-120} )); do
    bounded
    sleep 2
    ge "$(promq 'ddfg_actors_alive')" "$want" && { scaled=1; break; }
done
(( scaled )) || fail "ddfg_actors_alive did not reach $want after --scale actor=$want"
log "OK: --scale actor=$want: $want actors alive after $(( $(date +%s) - ts0 ))s"

# --- 7. the learner crashes: restarted, it resumes from its checkpoint ---------------------
lid=$(learner_id)
lrc0=$(docker inspect -f '{{.RestartCount}}' "$lid")
tl=$(date +%s)
log "docker kill -s SIGUSR1 learner (restart policy $(docker inspect -f '{{.HostConfig.RestartPolicy.Name}}' "$lid"))"
docker kill -s SIGUSR1 "$lid" >/dev/null
lstart= v1= resumed=0
while (( $(date +%s) - tl < ${COMPOSE_TEST_RESUME_S:-150} )); do
    bounded
    sleep 1
    read -r lrc lrun lst < <(docker inspect -f '{{.RestartCount}} {{.State.Running}} {{.State.StartedAt}}' "$lid")
    [[ -z $lstart ]] && (( lrc > lrc0 )) && [[ $lrun == true ]] && lstart=$(date -d "$lst" +%s) \
        && log "learner restarted by Docker (RestartCount $lrc0 -> $lrc)"
    [[ -n $lstart ]] || continue
    v=$(promq 'ddfg_weights_version'); vts=$(promq 'ddfg_weights_version' time)
    [[ -n $v ]] && gt "$vts" "$lstart" || continue
    [[ -z $v1 ]] && v1=$v && log "first weights_version after the restart: $v1 (0 would be a fresh run)"
    if gt "$v1" 0 && gt "$v" "$v1" && ge "$(promq 'ddfg_actors_alive')" "$ACTORS"; then
        resumed=1
        break
    fi
done
[[ -n $lstart ]] || fail "the killed learner was not restarted"
(( resumed )) || fail "after the learner's restart: weights_version first ${v1:-none}, now ${v:-?}" \
    "(want > 0 and rising), actors_alive $(promq 'ddfg_actors_alive')"
log "OK: learner resumed (weights_version $v1 -> $v, actors_alive $(promq 'ddfg_actors_alive'))" \
    "$(docker logs "$lid" 2>&1 | grep -m1 -o 'resumed .*' || true)"

# --- 8. `restart learner` (SIGTERM, by hand): it says "interrupted", the actors wait --------
# The actors must outlive it in their containers (no exit, no Docker restart) and go on
# with the resumed learner.
declare -A arc0
for c in $(compose ps -q actor); do arc0[$c]=$(docker inspect -f '{{.RestartCount}}' "$c"); done
v_before=$(promq 'ddfg_weights_version')
tr0=$(date +%s)
log "${COMPOSE[*]} restart learner (SIGTERM: checkpoint, status interrupted)"
compose restart -t 60 learner >/tmp/ddfg-compose-test-restart.log 2>&1 \
    || { sed 's/^/    /' /tmp/ddfg-compose-test-restart.log; fail "restart learner failed"; }
rstart=$(date -d "$(docker inspect -f '{{.State.StartedAt}}' "$lid")" +%s)
rv1= rok=0
while (( $(date +%s) - tr0 < ${COMPOSE_TEST_RESUME_S:-150} )); do
    bounded
    sleep 1
    v=$(promq 'ddfg_weights_version'); vts=$(promq 'ddfg_weights_version' time)
    [[ -n $v ]] && gt "$vts" "$rstart" || continue
    [[ -z $rv1 ]] && rv1=$v
    gt "$v" "$rv1" && ge "$(promq 'ddfg_actors_alive')" "$want" && { rok=1; break; }
done
(( rok )) || fail "after restart learner: weights_version first ${rv1:-none}, now ${v:-?}" \
    "(want rising), actors_alive $(promq 'ddfg_actors_alive') (want $want)"
gt "$rv1" 0 || fail "after restart learner: weights_version restarted from ${rv1} (a fresh run?)"
for c in "${!arc0[@]}"; do
    read -r st rc < <(docker inspect -f '{{.State.Status}} {{.RestartCount}}' "$c")
    [[ $st == running && $rc == "${arc0[$c]}" ]] \
        || fail "actor $(docker inspect -f '{{.Name}}' "$c") did not outlive restart learner" \
            "(status $st, RestartCount ${arc0[$c]} -> $rc)"
done
docker logs "$lid" 2>&1 | grep -q -i 'interrupt' \
    || fail "the learner's log does not say it was interrupted"
log "OK: restart learner: weights_version $v_before -> $rv1 -> $v, all ${#arc0[@]} actors" \
    "kept running (no exit, no Docker restart), actors_alive $(promq 'ddfg_actors_alive')"

# summary (through Prometheus, plus the run directory on the volume)
sum_line=""
for q in ddfg_env_steps_total ddfg_episodes_received_total ddfg_learner_updates_total \
         ddfg_weights_version ddfg_test_return 'sum(ddfg_messages_rejected_total) or vector(0)' \
         'histogram_quantile(0.5, sum by (le) (ddfg_policy_lag_bucket))'; do
    v=$(promq "$q")
    sum_line+=" $q=${v:-none}"
done
log "metrics:$sum_line"
lid=$(learner_id)
log "run dir /runs/$RUN_ID on volume ${COMPOSE_PROJECT_NAME}_runs:" \
    "$(docker exec -i "$lid" python - "/runs/$RUN_ID" <<'EOF'
import json, os, sys
d = sys.argv[1]
lines = [json.loads(x) for x in open(os.path.join(d, "metrics.jsonl")) if x.strip()]
evals = [x["test_return_mean"] for x in lines if x.get("test_return_mean") is not None]
ck = os.path.join(d, "checkpoints", "latest.pt")
print(" ".join(sorted(os.listdir(d))) + ";",
      f"checkpoints/latest.pt {os.path.getsize(ck)} bytes;" if os.path.exists(ck) else "no checkpoint;",
      f"metrics.jsonl {len(lines)} lines, {len(evals)} evaluations,",
      f"last test_return_mean {evals[-1] if evals else None}")
EOF
)"
RESULT=PASS
