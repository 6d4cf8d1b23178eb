#!/usr/bin/env bash
# The GPU checks of learner.device in one short script, for a machine with a CUDA GPU (the
# device tool's `run`: `bash scripts/gpu_check.sh`, about 5 minutes). Its torch is the
# machine's own; the tests and the bench need no Zenoh. Writes under ${OUT:-runs/gpu_check}:
# gpu.txt, tests.log (tests/learner/test_device.py: CUDA learner == CPU learner, a CUDA
# checkpoint resumed on the CPU), bench_device.json (CPU vs CUDA update times, one process).
set -uo pipefail
out=${OUT:-runs/gpu_check}
mkdir -p "$out"
export PYTHONPATH=$PWD${PYTHONPATH:+:$PYTHONPATH} PYTHONUNBUFFERED=1
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee "$out/gpu.txt"
python3 -c "import torch; print('torch', torch.__version__, 'cuda', torch.cuda.is_available())" \
    | tee -a "$out/gpu.txt"
timeout 240 python3 -m pytest -q -p no:cacheprovider -o addopts="" tests/learner/test_device.py \
    2>&1 | tee "$out/tests.log"
timeout 240 python3 -m bench.bench_device --out "$out/bench_device.json" --threads 16 \
    2>&1 | tee "$out/bench.log"
