# VDN: Q_tot = sum_i Q_i(tau_i, u_i) over the shared GRU's per-agent utilities; per-agent
# argmax acts (ddfg/algos/mixing.py). Same function as ddfg with graph_policy=none and
# qtot_scaling=sum on the same parameters.
algo:
  name: vdn
  lr_q: 0.0007  # the paper's 7e-4 for VDN on predator-prey (appendix D)
