#!/usr/bin/env bash
# The head container (deploy/cluster/docker-compose.yml): Ray's head node, then the learner.
#
# Ray's head offers HEAD_CPUS CPUs but not ACTOR_RESOURCE, so the actors (which ask for one
# each: run.actor_resources) go to the workers. The learner is `ddfg train run.mode=ray`, the
# Ray driver, listening for Zenoh on 0.0.0.0:7447; actors connect to head:7447. When the
# learner dies by a signal (SIGKILL, OOM) this loop starts it again with --resume: it comes
# back from its checkpoint with the on-disk replay (replay.persist), and Ray, which ended the
# actors the dead driver owned, gets new ones from the new driver. A clean end (exit 0: the
# budget; 130: SIGTERM) ends the loop. Its pid is in $DDFG_PID_FILE (/tmp/ddfg-train.pid).
set -u
ip=$(python3 -c 'import socket; print(socket.gethostbyname(socket.gethostname()))')
ray start --head --node-ip-address="$ip" --port=6379 --num-cpus="${HEAD_CPUS:-2}" \
    --include-dashboard=false --disable-usage-stats --object-store-memory=100000000 \
    || exit 1
run_dir=/runs/${RUN_ID:-cluster}
pid_file=${DDFG_PID_FILE:-/tmp/ddfg-train.pid}
pid=
trap '[[ -n $pid ]] && kill -TERM "$pid" 2>/dev/null; wait "$pid"; ray stop --force >/dev/null 2>&1; exit 143' TERM INT
starts=0
while :; do
    resume=()
    [[ -f $run_dir/config.yaml ]] && resume=(--resume)
    starts=$(( starts + 1 ))
    echo "head.sh: starting the learner (start $starts${resume:+, --resume})"
    # shellcheck disable=SC2086  # DDFG_OVERRIDES: more key=value words
    ddfg train "${resume[@]}" --ray-address auto --config "$DDFG_CONFIG" \
        run.mode=ray run.id="${RUN_ID:-cluster}" run.dir="$run_dir" \
        run.num_actors="${ACTORS:-2}" run.actor_resources="{${ACTOR_RESOURCE}: 1}" \
        transport.listen=tcp/0.0.0.0:7447 transport.connect=tcp/head:7447 \
        metrics.port=9100 ${DDFG_OVERRIDES:-} &
    pid=$!
    echo "$pid" >"$pid_file"
    wait "$pid"
    rc=$?
    pid=
    case $rc in
        0 | 130) echo "head.sh: the learner ended (exit $rc)"; break ;;
        1) echo "head.sh: the learner failed at start (exit 1); trying again in 5 s"; sleep 5 ;;
        *) echo "head.sh: the learner died (exit $rc); restarting it with --resume"; sleep 1 ;;
    esac
done
# the run is over: keep Ray's head up until the container is stopped
sleep infinity & wait $!
