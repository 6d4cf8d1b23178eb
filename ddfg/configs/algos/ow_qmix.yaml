# OW-QMIX (optimistically weighted QMIX): as cw_qmix, but the QMIX loss has weight 1 where
# Q_tot(s, u) is below the target (underestimates), alpha elsewhere.
algo:
  name: ow_qmix
  # lr_q: default.yaml's 1e-3, the paper's lr for OW-QMIX
  central_embed: 256         # width of the unrestricted central Q*
  wqmix_alpha: 0.1           # weight of the QMIX loss outside the "good" set
  mixing_embed: 32           # mixer width
  hypernet_embed: 64         # hidden width of its hypernetworks
