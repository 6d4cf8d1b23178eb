# QTRAN-base: per-agent utilities, a joint Q_jt(s, u) (TD-trained) and V_jt(s); loss
# td + opt_weight * opt + nopt_weight * nopt (the "min" non-optimal form), ddfg/algos/qtran.py.
algo:
  name: qtran
  lr_q: 0.0007  # the paper's 7e-4 for QTRAN on predator-prey (appendix D)
  qtran_opt_weight: 1.0      # reference-notes
  qtran_nopt_weight: 0.1     # reference-notes; DCG's runs used 10
  mixing_embed: 32           # the joint nets' width
  hypernet_embed: 64         # their per-agent encoders
