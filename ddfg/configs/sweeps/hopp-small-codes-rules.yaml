# The reduced HO-PP grid of hopp-small.yaml on the env rules of the code behind the paper's
# curves (catch from the 4 orthogonal cells, moves into occupied cells allowed): the
# like-for-like comparison with the paper's table. DDFG runs from recipes/codes-rules.yaml
# (its exploration and loss schedule: on these rules its defaults stay on the "never catch"
# plateau, experiments/log.md §4.6-4.8); the baselines with their defaults. The env rules are
# in base too, so that every row plays the same game whatever codes-rules.yaml holds.
#   ddfg sweep --config deploy/configs/sweeps/hopp-small-codes-rules.yaml
#   ddfg report runs/sweeps/hopp-small-codes-rules/*-s? --out runs/report-small-codes-rules
name: hopp-small-codes-rules
base: [run.total_env_steps=500000, env.penalty=-1, env.time_penalty=0, checkpoint.keep_q_buffer=true,
       env.catch_neighbourhood=4, env.mask_occupied=false]
axes:
  algo:
    ddfg: {config: ../recipes/codes-rules.yaml, overrides: [algo.name=ddfg]}
    vdn: [algo.name=vdn]
    qmix: [algo.name=qmix]
    dcg: [algo.name=dcg]
    sopcg: [algo.name=sopcg]
    cw_qmix: [algo.name=cw_qmix]
    rmappo: [algo.name=rmappo]
seeds: [0, 1]
max_parallel: 2      # two learning runs at once on 2 cores
