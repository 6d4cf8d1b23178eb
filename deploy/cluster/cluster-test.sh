#!/usr/bin/env bash
# make cluster-test: a real multi-node Ray cluster on this machine loses a node, then its
# learner (deploy/cluster/docker-compose.yml; docs/deploy.md, "A multi-node Ray cluster").
#
#  1. the engine as make compose-test finds or starts it (Debian's docker.io, dockerd);
#  2. the images through the offline path (deploy/build-images.sh --no-prometheus: stand-in
#     base, local wheelhouse with the CPU torch and ray, `docker build --network none`);
#  3. up: a Ray head container (the learner: `ddfg train run.mode=ray`, Zenoh on head:7447)
#     and two Ray worker containers offering the actors' resource, on an internal network of
#     their own, as its own compose project, no port published;
#  4. training starts with actors on BOTH workers (their "ddfg actor K" processes there, none
#     on the head), ACTORS alive at the learner, updates rising;
#  5. `docker kill` one worker (SIGKILL: the node is gone): within REPLACE_S (60 s) Ray has
#     placed its actors again on the other worker, they are alive at the learner, and the
#     learner's updates keep rising;
#  6. SIGKILL the head's learner process (the Ray driver): head.sh starts it again with
#     --resume; it comes back with its replay (the resumed line of metrics.jsonl holds the
#     episodes and ids it had at the kill, less at most those queued for the writer), new
#     actors are placed on the surviving worker, and its updates rise;
#  7. always tears the project down (`down -v`, trap).
# Every recovery time is measured and printed. The learner's metrics are read inside the
# head (probe.py through docker exec). Bounded: CLUSTER_TEST_LIMIT_S (default 840 s).
set -euo pipefail
cd "$(dirname "$0")/../.."

T0=$(date +%s)
LIMIT_S=${CLUSTER_TEST_LIMIT_S:-840}
ACTORS=${ACTORS:-2}
UP_S=${CLUSTER_TEST_UP_S:-360}          # up -> actors on both workers, updates rising
REPLACE_S=${CLUSTER_TEST_REPLACE_S:-60}  # worker killed -> its actors placed on the other
RESUME_S=${CLUSTER_TEST_RESUME_S:-240}   # learner killed -> back, actors alive, updates rising
QUEUE=64                                 # the replay writer's queue (docs/deploy.md)

exec 3>&1 4>&2
log() { printf '[cluster-test %4ss] %s\n' "$(( $(date +%s) - T0 ))" "$*" >&3; }
fail() { log "FAIL: $*"; exit 1; }
left() { echo $(( LIMIT_S - ($(date +%s) - T0) )); }
bounded() { (( $(left) > 0 )) || fail "time limit of ${LIMIT_S}s reached"; }
now_ms() { date +%s%3N; }
secs_since() { python3 -c 'import sys, time; print(f"{time.time() - int(sys.argv[1]) / 1000:.1f}")' "$1"; }

# --- 1. engine (deploy/engine.sh) --------------------------------------------------------
. deploy/engine.sh
ensure_engine cluster-test
trap stop_dockerd EXIT

# --- 2. images -----------------------------------------------------------------------------
tb=$(date +%s)
timeout "$(left)" deploy/build-images.sh --no-prometheus || fail "building the images failed or timed out"
BUILD_S=$(( $(date +%s) - tb ))
log "images ready in ${BUILD_S}s (ray $(docker run --rm --entrypoint python "${DDFG_IMAGE:-ddfg:latest}" \
    -c 'import ray; print(ray.__version__)' 2>/dev/null || echo MISSING))"
bounded

# --- 3. the cluster ------------------------------------------------------------------------
export COMPOSE_PROJECT_NAME=ddfgcluster$$
export COMPOSE_FILE=deploy/cluster/docker-compose.yml
export RAY_AUTH_TOKEN=$(python3 -c 'import secrets; print(secrets.token_hex(16))')
export RUN_ID=cluster-$(date +%Y%m%d-%H%M%S)
export ACTORS
RUN_DIR=/runs/$RUN_ID
compose() { "${COMPOSE[@]}" "$@"; }
cid() { compose ps -q "$1"; }

RESULT=FAIL
teardown() {
    local rc=$?
    trap - EXIT INT TERM
    exec 1>&3 2>&4
    if [[ $RESULT != PASS ]]; then
        log "state at failure:"
        compose ps 2>&1 | sed 's/^/    /' || true
        compose logs --no-color --tail=30 head worker1 worker2 2>&1 | sed 's/^/    /' || true
    fi
    log "teardown: ${COMPOSE[*]} down -v"
    compose down -v --remove-orphans -t 10 >/tmp/ddfg-cluster-test-down.log 2>&1 \
        || tail -n 5 /tmp/ddfg-cluster-test-down.log
    local c v
    c=$(docker ps -aq --filter "label=com.docker.compose.project=$COMPOSE_PROJECT_NAME" | wc -l)
    v=$(docker volume ls -q --filter "label=com.docker.compose.project=$COMPOSE_PROJECT_NAME" | wc -l)
    log "teardown done ($c containers, $v volumes of $COMPOSE_PROJECT_NAME left)"
    stop_dockerd
    log "cluster-test: $RESULT in $(( $(date +%s) - T0 ))s (images ${BUILD_S}s)${TIMES:+; $TIMES}"
    [[ $RESULT == PASS ]] && exit 0
    exit $(( rc == 0 ? 1 : rc ))
}
trap teardown EXIT
trap 'log "interrupted"; exit 130' INT TERM
trap 'log "FAIL: line $LINENO: $BASH_COMMAND exited $?"' ERR

# probe CONTAINER ARGS... -> one JSON line (probe.py inside the container), "{}" on failure
probe() { local c=$1; shift; timeout 20 docker exec "$c" python /cluster/probe.py "$@" 2>/dev/null || echo '{}'; }
# jget JSON PATH -> the value at PATH (a.b.c), "" when missing or null
jget() {
    python3 - "$1" "$2" <<'PY'
import json, sys
try:
    v = json.loads(sys.argv[1])
    for k in sys.argv[2].split("|"):
        v = v[k]
except (ValueError, KeyError, TypeError):
    v = None
if isinstance(v, (dict, list)):
    print(json.dumps(v))
else:
    print("" if v is None else (f"{v:g}" if isinstance(v, float) else v))
PY
}
ge() { python3 -c 'import sys; a, b = sys.argv[1:]; sys.exit(0 if a and b and float(a) >= float(b) else 1)' "$1" "$2"; }
gt() { python3 -c 'import sys; a, b = sys.argv[1:]; sys.exit(0 if a and b and float(a) > float(b) else 1)' "$1" "$2"; }
U='metrics|ddfg_learner_updates_total'
ALIVE='metrics|ddfg_actors_alive'

log "up: project $COMPOSE_PROJECT_NAME, run.id $RUN_ID, $ACTORS actors, head + worker1 + worker2"
tu=$(date +%s)
compose up -d --no-build >/tmp/ddfg-cluster-test-up.log 2>&1 \
    || { sed 's/^/    /' /tmp/ddfg-cluster-test-up.log; fail "${COMPOSE[*]} up failed"; }
HEAD=$(cid head) W1=$(cid worker1) W2=$(cid worker2)
[[ -n $HEAD && -n $W1 && -n $W2 ]] || fail "head, worker1, worker2 not all created"

# --- 4. actors on both workers, updates rising ---------------------------------------------
u0= ok=0 last_print=0
while (( $(date +%s) - tu < UP_S )); do
    bounded
    sleep 3
    [[ $(docker inspect -f '{{.State.Running}}' "$HEAD") == true ]] || fail "the head container exited"
    m=$(probe "$HEAD" metrics)
    n1=$(jget "$(probe "$W1" actors)" n) n2=$(jget "$(probe "$W2" actors)" n)
    nh=$(jget "$(probe "$HEAD" actors)" n)
    u=$(jget "$m" "$U") alive=$(jget "$m" "$ALIVE")
    [[ -z $u0 && -n $u ]] && u0=$u
    if (( $(date +%s) - last_print >= 15 )); then
        last_print=$(date +%s)
        log "actors: worker1=${n1:-?} worker2=${n2:-?} head=${nh:-?}; alive=${alive:-?} updates=${u:-?}"
    fi
    if ge "${n1:-0}" 1 && ge "${n2:-0}" 1 && [[ ${nh:-x} == 0 ]] && ge "$alive" "$ACTORS" \
        && gt "$u" "${u0:-0}"; then
        ok=1
        break
    fi
done
(( ok )) || fail "within ${UP_S}s: actors worker1=${n1:-?} worker2=${n2:-?} head=${nh:-?}" \
    "(want >= 1, >= 1, 0), alive=${alive:-?} (want $ACTORS), updates ${u0:-none} -> ${u:-?}"
UP_TOOK=$(( $(date +%s) - tu ))
log "OK after ${UP_TOOK}s: actors on worker1=$n1 worker2=$n2 head=$nh; alive=$alive;" \
    "updates $u0 -> $u"
log "    worker1: $(jget "$(probe "$W1" actors)" titles)"
log "    worker2: $(jget "$(probe "$W2" actors)" titles)"
log "    Zenoh over the cluster network: $(docker exec "$HEAD" python -c '
print(open("/proc/net/tcp").read().count(":1D17 "), "tcp sockets on port 7447 at the head")' \
    2>/dev/null || echo ?)"
log "    net in/out: head $(docker stats --no-stream --format '{{.NetIO}}' "$HEAD")," \
    "worker1 $(docker stats --no-stream --format '{{.NetIO}}' "$W1")," \
    "worker2 $(docker stats --no-stream --format '{{.NetIO}}' "$W2")"

# --- 5. a worker node is lost --------------------------------------------------------------
lost=$n1
u_kill=$(jget "$(probe "$HEAD" metrics)" "$U")
log "docker kill worker1 (SIGKILL; no restart policy: the node stays lost) with $lost actors"
tk=$(now_ms)
docker kill "$W1" >/dev/null
t_dip= t_placed= t_alive= t_rise= alive= n2= u=
while :; do
    bounded
    el=$(secs_since "$tk")
    ge "$el" "$(( REPLACE_S + 60 ))" && break   # (measured past the bound, then failed)
    sleep 1
    m=$(probe "$HEAD" metrics)
    alive=$(jget "$m" "$ALIVE") u=$(jget "$m" "$U")
    n2=$(jget "$(probe "$W2" actors)" n)
    [[ -z $t_dip && -n $alive ]] && ! ge "$alive" "$ACTORS" && t_dip=$(secs_since "$tk") \
        && log "ddfg_actors_alive dipped to $alive ${t_dip}s after the kill"
    [[ -z $t_placed ]] && ge "${n2:-0}" "$ACTORS" && t_placed=$(secs_since "$tk") \
        && log "worker2 holds all $n2 actors ${t_placed}s after the kill"
    [[ -n $t_placed && -z $t_alive ]] && ge "$alive" "$ACTORS" && t_alive=$(secs_since "$tk") \
        && log "ddfg_actors_alive back to $alive ${t_alive}s after the kill"
    [[ -n $t_alive && -z $t_rise ]] && gt "$u" "$u_kill" && t_rise=$(secs_since "$tk")
    [[ -n $t_alive && -n $t_rise ]] && break
done
[[ -n $t_placed ]] || fail "worker1's actors were not placed on worker2 within $(( REPLACE_S + 60 ))s" \
    "(worker2 has ${n2:-?} of $ACTORS)"
ge "$REPLACE_S" "$t_placed" || fail "worker1's actors took ${t_placed}s to be placed on worker2 (bound ${REPLACE_S}s)"
[[ -n $t_alive ]] || fail "ddfg_actors_alive ${alive:-?} did not come back to $ACTORS"
[[ -n $t_rise ]] || fail "the learner's updates stopped at ${u:-?} (${u_kill} at the kill)"
ge "$REPLACE_S" "$t_alive" || fail "the actors were alive again only ${t_alive}s after the kill (bound ${REPLACE_S}s)"
# and they keep rising: two more readings, each above the one before
u_a=$u
for _ in 1 2; do
    sleep 5
    u_b=$(jget "$(probe "$HEAD" metrics)" "$U")
    gt "$u_b" "$u_a" || fail "updates stalled after the node loss ($u_a -> ${u_b:-?})"
    u_a=$u_b
done
log "OK: node lost; actors on worker2 after ${t_placed}s, alive at the learner after ${t_alive}s" \
    "(dip seen after ${t_dip:-never}s), updates $u_kill -> $u_b, rising"
TIMES="up ${UP_TOOK}s, worker lost -> actors placed ${t_placed}s / alive ${t_alive}s"

# --- 6. the learner process on the head is killed ------------------------------------------
m=$(probe "$HEAD" metrics)
pid=$(jget "$m" pid)
q=$(jget "$m" 'metrics|ddfg_replay_episodes{buffer="q"}')
first=$(jget "$m" 'metrics|ddfg_replay_first_id') last=$(jget "$m" 'metrics|ddfg_replay_last_id')
queued=$(jget "$m" 'metrics|ddfg_replay_store_queue')
[[ -n $pid && -n $q ]] || fail "no learner pid or replay count before the kill: $m"
gt "$q" 0 || fail "the replay is empty before the learner's kill"
log "kill -9 the learner (ddfg train, pid $pid in the head) with a Q replay of $q episodes" \
    "(ids $first..$last, ${queued:-?} queued for the writer)"
tl=$(now_ms)
docker exec "$HEAD" bash -c 'kill -9 "$1"' _ "$pid"  # (kill: a builtin)
t_metrics= t_actors= t_up= res= u1= pid2= alive=
while :; do
    bounded
    el=$(secs_since "$tl")
    ge "$el" "$RESUME_S" && break
    sleep 1
    m=$(probe "$HEAD" metrics)
    pid2=$(jget "$m" pid)
    [[ -n $pid2 && $pid2 != "$pid" ]] || continue
    u=$(jget "$m" "$U") alive=$(jget "$m" "$ALIVE")
    [[ -n $u ]] || continue
    if [[ -z $t_metrics ]]; then
        t_metrics=$(secs_since "$tl") u1=$u
        res=$(jget "$(probe "$HEAD" resumed "$RUN_DIR")" resumed)
        log "learner back (pid $pid2): /metrics answers ${t_metrics}s after the kill; resumed: $res"
    fi
    [[ -z $t_actors ]] && ge "$alive" "$ACTORS" && t_actors=$(secs_since "$tl") \
        && log "ddfg_actors_alive back to $alive ${t_actors}s after the kill" \
               "(worker2: $(jget "$(probe "$W2" actors)" n) actors)"
    [[ -n $t_actors && -z $t_up ]] && gt "$u" "$u1" && t_up=$(secs_since "$tl")
    [[ -n $t_actors && -n $t_up ]] && break
done
[[ -n $t_metrics ]] || fail "the learner did not come back within ${RESUME_S}s (pid ${pid2:-none})"
[[ -n $t_actors ]] || fail "after the learner's restart, actors alive ${alive:-?} (want $ACTORS within ${RESUME_S}s)"
[[ -n $t_up ]] || fail "after the learner's restart, updates did not rise (${u1} -> ${u:-?})"
# its replay: what it had at the kill, less at most the writer's queue
rq=$(python3 -c 'import json, sys; print(json.loads(sys.argv[1]).get("replay_episodes", ""))' "$res" 2>/dev/null || true)
rlast=$(python3 -c 'import json, sys; print(json.loads(sys.argv[1]).get("replay_last_id", ""))' "$res" 2>/dev/null || true)
rfirst=$(python3 -c 'import json, sys; print(json.loads(sys.argv[1]).get("replay_first_id", ""))' "$res" 2>/dev/null || true)
[[ -n $rq && -n $rlast ]] || fail "the restarted learner's metrics.jsonl has no resumed line with its replay: ${res:-none}"
ge "$rq" "$(( ${q%.*} - QUEUE ))" || fail "the restarted learner reloaded $rq episodes, $q at the kill (queue $QUEUE)"
ge "$rlast" "$(( ${last%.*} - QUEUE ))" || fail "the reloaded replay ends at id $rlast, $last at the kill"
ge "$rfirst" "${first%.*}" || fail "the reloaded replay starts at id $rfirst, before $first at the kill"
log "OK: learner restarted with its replay ($rq episodes, ids $rfirst..$rlast; $q, $first..$last" \
    "at the kill); /metrics back after ${t_metrics}s, $ACTORS actors alive after ${t_actors}s," \
    "updates rising after ${t_up}s"
TIMES+=", learner killed -> /metrics ${t_metrics}s / actors alive ${t_actors}s / updates ${t_up}s"
log "head.sh: $(docker logs "$HEAD" 2>&1 | grep -c '^head.sh: starting the learner') learner starts;" \
    "$(docker logs "$HEAD" 2>&1 | grep -m1 'head.sh: the learner died' || true)"
RESULT=PASS
