# DDFG on SMAC-like battles (SMAX, or SMAC where StarCraft II exists) with the paper's SMAC
# settings (../shared reference notes, "Settings of the released runs", SMAC column):
# Dmax 2, M = floor(C(N, 2) * 0.3) factors (3s5z: 8), Q lr 5e-4, gamma 0.97, GAE lambda
# 0.95, graph lr 1e-6, no reward normalisation, the plain MSE TD loss (the optimism of the
# HO-PP default is for its relative overgeneralisation), 32 greedy episodes every 20k steps.
#   ddfg train --config deploy/configs/recipes/smac.yaml "env.kwargs={map_name: 5m_vs_6m}"
# Other algorithms take the common part on the command line (experiments/log.md §10):
#   env.name=smax algo.lr_q=0.0005 algo.gamma=0.97 algo.reward_normalisation=false
#   eval.every_env_steps=20000 eval.episodes=32
env:
  name: smax
  kwargs: {map_name: 3s5z}
algo:
  name: ddfg
  graph_policy: learned
  max_order: 2
  lr_q: 0.0005
  gamma: 0.97
  reward_normalisation: false
  lr_graph: 0.000001
  gae_lambda: 0.95
  td_over_weight: 1.0
  td_over_weight_finish: null
  # the settings its runs had (the HO-PP default since 2026-12-24: rank 2, the bias, replay 500, 8 updates)
  cp_rank: 1
  explore_bias_std: 0.0
replay:
  q_episodes: 5000
  updates_per_round: 4
eval:
  every_env_steps: 20000
  episodes: 32
