# The paper's HO-PP grid (its figures 3-4): every algorithm x miscoordination penalty x
# time penalty, 2M env steps, 5 seeds. About 85 minutes a run on 2 cores alone: for a
# cluster (max_parallel = the runs it holds at once) or many sessions (the sweep resumes).
#   ddfg sweep --config deploy/configs/sweeps/hopp-paper.yaml --max-parallel 8
name: hopp-paper
base: [run.total_env_steps=2000000, checkpoint.keep_q_buffer=true]
axes:
  algo:
    ddfg: [algo.name=ddfg]
    vdn: [algo.name=vdn]
    qmix: [algo.name=qmix]
    cw_qmix: [algo.name=cw_qmix]
    ow_qmix: [algo.name=ow_qmix]
    qtran: [algo.name=qtran]
    qplex: [algo.name=qplex]
    dcg: [algo.name=dcg]
    sopcg: [algo.name=sopcg]
    casec: [algo.name=casec]
    rmappo: [algo.name=rmappo]
  setting:
    p0: [env.penalty=0, env.time_penalty=0]
    p05: [env.penalty=-0.5, env.time_penalty=0]
    p1: [env.penalty=-1, env.time_penalty=0]
    p15: [env.penalty=-1.5, env.time_penalty=0]
    p05r01: [env.penalty=-0.5, env.time_penalty=-0.1]
    p1r01: [env.penalty=-1, env.time_penalty=-0.1]
seeds: [0, 1, 2, 3, 4]
max_parallel: 2
