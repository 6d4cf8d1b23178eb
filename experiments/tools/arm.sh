#!/usr/bin/env bash
# One experiment arm of experiments/log.md: `ddfg train` in the background from a frozen
# copy of the code (a git worktree of HEAD beside the checkout, ../exp-REV, so edits
# meanwhile never reach a running or restarted process), its own ports, its log beside the
# run dir.
#   experiments/tools/arm.sh NAME SLOT [--config FILE] [key=value ...]   (SLOT 1..4: ports)
# The run dir is runs/NAME; continue a stopped arm with the same command plus --resume.
# PYTHONSAFEPATH: `python -c` would put the working directory (the checkout) ahead of
# PYTHONPATH, and the arm would run the checkout's code, a module first imported late in
# the run coming from whatever the checkout holds then. Arms started by this script before
# 2026-12-22 from the checkout's root ran the checkout's code of their start.
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
name=$1; slot=$2; shift 2
rev=$(git -C "$root" rev-parse --short HEAD)
code=${CODE_DIR:-$root/../exp-$rev}
[ -d "$code" ] || git -C "$root" worktree add --detach "$code" "$rev" >/dev/null
code=$(cd "$code" && pwd)  # without ..: the check below compares paths
mkdir -p "$root/runs"
export PYTHONSAFEPATH=1
PYTHONPATH=$code nohup "$root/.venv/bin/python" -c "from launch.cli import main; main()" train \
    "$@" "run.dir=$root/runs/$name" run.progress=false checkpoint.keep_q_buffer=true \
    "transport.listen=tcp/127.0.0.1:$((7550 + slot))" "metrics.port=$((9150 + slot))" \
    >> "$root/runs/$name.log" 2>&1 &
echo $! > "$root/runs/$name.pid"
echo "started $name (pid $!) from $code at $(git -C "$code" rev-parse --short HEAD)"
PYTHONPATH=$code "$root/.venv/bin/python" -c "import launch, sys
sys.exit(0 if launch.__file__.startswith('$code/') else 'arm.sh: code from ' + launch.__file__)"
