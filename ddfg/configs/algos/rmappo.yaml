# RMAPPO: recurrent MAPPO, on-policy (ddfg/algos/rmappo.py): a shared recurrent actor
# sampled by the actors, a centralised value V(s), PPO with GAE and value normalisation
# on the latest episodes. The settings follow MAPPO's defaults where the paper gives none.
algo:
  name: rmappo
  lr_actor: 0.0005
  lr_critic: 0.0005
  ppo_epochs: 5
  ppo_clip: 0.2
  gae_lambda: 0.95
  entropy_coef: 0.01
  value_coef: 1.0
  value_norm: true           # the critic regresses on returns standardised by running moments
  critic_hidden: 64
  # not used: epsilon_* (actions are sampled from the policy), target_update_episodes
replay:
  q_episodes: 8              # the Q replay is not trained on (its minimum size)
  batch_episodes: 8
  graph_episodes: 16         # each round's PPO data: the latest 16 episodes ...
  update_every_episodes: 16  # ... one round per 16 new ones (each episode trains one round)
  updates_per_round: 1
