# QPLEX: duplex dueling, Q_tot = sum_i V_i(s) + sum_i lambda_i(s, u) A_i(s, u_i) with a
# positive state-conditioned transformation and lambda from multi-head attention over the
# state and joint action (advantages detached in the lambda term), ddfg/algos/qplex.py.
algo:
  name: qplex
  lr_q: 0.0007  # the paper's 7e-4 for QPLEX on predator-prey (appendix D; its SMAC runs 1e-4)
  qplex_heads: 4             # attention heads of lambda (reference-notes)
  mixing_embed: 32           # the transformation's hypernetworks
  hypernet_embed: 64         # the attention networks
