# MADDPG (discrete): a shared recurrent actor sampled by hard Gumbel-softmax, one central team
# critic Q(s, u_1..u_N) on the state and all one-hot actions, soft targets (ddfg/algos/maddpg.py).
# Exploration: training samples the actor (Gumbel-max) and, as the paper does for every
# algorithm, mixes in epsilon-greedy on the usual schedule (epsilon_start/finish/anneal_steps);
# epsilon 0 means greedy (argmax of the masked logits), so keep epsilon_finish > 0.
# Not used by maddpg: target_update_episodes (targets move softly by maddpg_tau per step).
algo:
  name: maddpg
  lr_q: 0.0007               # critic lr: the paper's 7e-4 for MADDPG on predator-prey
  lr_actor: 0.0007           # actor lr: the same 7e-4 (the paper gives one lr per method)
  maddpg_tau: 0.01           # soft target rate per gradient step
  gumbel_temperature: 1.0
  maddpg_action_reg: 0.001   # reference-notes: weight of mean(logits^2)
  # default.yaml's grad_clip_q 10 (both the critic and the actor) and hidden_dim 64 (actor
  # GRU and critic MLP width)
