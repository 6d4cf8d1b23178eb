#!/usr/bin/env bash
# One experiment arm of experiments/log.md: `ddfg train` in the background from a frozen
# copy of the code (a git worktree of HEAD beside the checkout, ../exp-REV, so edits
# meanwhile never reach a running or restarted process), its own ports, its log beside the
# run dir.
#   experiments/tools/arm.sh NAME SLOT [--config FILE] [key=value ...]   (SLOT 1..4: ports)
# The run dir is runs/NAME; continue a stopped arm with the same command plus --resume.
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
name=$1; slot=$2; shift 2
rev=$(git -C "$root" rev-parse --short HEAD)
code=${CODE_DIR:-$root/../exp-$rev}
[ -d "$code" ] || git -C "$root" worktree add --detach "$code" "$rev" >/dev/null
mkdir -p "$root/runs"
PYTHONPATH=$code nohup "$root/.venv/bin/python" -c "from launch.cli import main; main()" train \
    "$@" "run.dir=$root/runs/$name" run.progress=false checkpoint.keep_q_buffer=true \
    "transport.listen=tcp/127.0.0.1:$((7550 + slot))" "metrics.port=$((9150 + slot))" \
    >> "$root/runs/$name.log" 2>&1 &
echo $! > "$root/runs/$name.pid"
echo "started $name (pid $!) from $code at $(git -C "$code" rev-parse --short HEAD)"
