#!/usr/bin/env bash
# A worker container (deploy/cluster/docker-compose.yml): a Ray worker node of the head's
# cluster that offers WORKER_CPUS CPUs (default ACTORS) and as many ACTOR_RESOURCE, so that
# one worker can hold every actor when the other is lost. It runs in the foreground
# (--block): the container lives as long as the node.
set -u
ip=$(python3 -c 'import socket; print(socket.gethostbyname(socket.gethostname()))')
n=${WORKER_CPUS:-}
n=${n:-${ACTORS:-2}}
for i in $(seq 60); do  # the head's GCS may still be starting
    ray start --address=head:6379 --node-ip-address="$ip" --num-cpus="$n" \
        --resources="{\"${ACTOR_RESOURCE}\": $n}" --object-store-memory=100000000 \
        --disable-usage-stats --block && exit 0
    echo "worker.sh: ray start failed (try $i); again in 2 s"
    sleep 2
done
exit 1
