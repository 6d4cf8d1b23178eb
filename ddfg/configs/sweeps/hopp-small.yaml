# The reduced HO-PP grid that fits a 2-core machine: p = -1, r = 0, 2 seeds x 500k env
# steps per algorithm (the paper's figure 3 algorithms).
#   ddfg sweep --config deploy/configs/sweeps/hopp-small.yaml
#   ddfg report runs/sweeps/hopp-small/*-s? --out runs/report-small
name: hopp-small
base: [run.total_env_steps=500000, env.penalty=-1, env.time_penalty=0, checkpoint.keep_q_buffer=true]
axes:
  algo:
    ddfg: [algo.name=ddfg]
    vdn: [algo.name=vdn]
    qmix: [algo.name=qmix]
    dcg: [algo.name=dcg]
    sopcg: [algo.name=sopcg]
    cw_qmix: [algo.name=cw_qmix]
    rmappo: [algo.name=rmappo]
seeds: [0, 1]
max_parallel: 2      # two learning runs at once on 2 cores
