# QMIX: monotone hypernetwork mixer of the per-agent utilities on the state
# (ddfg/algos/mixing.py, ddfg/method/mixers.py: QMixer); per-agent argmax acts.
algo:
  name: qmix
  lr_q: 0.0007  # the paper's 7e-4 for QMIX on predator-prey (appendix D)
  mixing_embed: 32           # mixer width (reference-notes)
  hypernet_embed: 64         # hidden width of its hypernetworks
