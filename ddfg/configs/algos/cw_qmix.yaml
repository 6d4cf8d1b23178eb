# CW-QMIX (centrally weighted QMIX): a QMIX Q_tot and an unrestricted central Q* (its own
# agent networks + a 3-layer feed-forward net on the state and their chosen-action utilities)
# both regress on r + gamma Q*^-(s', argmax Q_tot); the QMIX loss has weight 1 where u is
# Q_tot's greedy joint action or the target exceeds Q*(s, u*), alpha elsewhere.
algo:
  name: cw_qmix
  # lr_q: default.yaml's 1e-3, the paper's lr for CW-QMIX
  central_embed: 256         # width of the unrestricted central Q*
  wqmix_alpha: 0.1           # weight of the QMIX loss outside the "good" set
  mixing_embed: 32           # mixer width
  hypernet_embed: 64         # hidden width of its hypernetworks
