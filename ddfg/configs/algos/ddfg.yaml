# DDFG: dynamic factor graphs from a learned (or uniform) graph policy, max-plus on them.
# Its settings (ddfg/algos/ddfg.py: DDFGSettings); the common ones are in default.yaml.
algo:
  name: ddfg
  graph_policy: random       # random (uniform: the paper's published runs) | learned | full | none
  max_order: 3               # Dmax
  n_factors: null            # M; null = floor(C(N, Dmax) * factor_fraction)
  factor_fraction: 0.3
  cp_rank: 2                 # K: rank 2 pair tables can hold "both catch: good, one: bad"
  explore_bias_std: 3.0      # each training episode leans one way for its whole length,
  explore_bias_anneal_start: 100000  # falling to 0 over 100k-200k env steps: it finds the
  explore_bias_anneal_steps: 100000  # first joint catches; the small replay soon drops its reckless ones
  qtot_scaling: mean         # mean (per order, summed over orders) | sum
  maxplus_iterations: 4
  maxplus_damping: 0.0
  maxplus_variant: exact     # | paper_code (the released code's rule, slow: recipes/paper-code.yaml)
  hyper_hidden: 64
  graph_embed: 32
  lr_v: 0.0005
  lr_graph: 0.00001
  graph_init_gain: 0.0       # logit layer init x this; 0: exactly uniform (paper's code: 0.01)
  graph_train_start: 0       # env steps before the graph policy trains (paper's code: never)
  grad_clip_graph: 0.5
  gae_lambda: 0.97
  ppo_clip: 0.2
  ppo_epochs: 10
  entropy_coef: 0.01         # weight of the graph policy's entropy bonus
  graph_advantage: value     # a factor is rewarded for: value (paper: GAE of Q_j - V_j) | marginal (Q_tot of the greedy choice with it minus without it)
  graph_draws: replacement   # a factor's Dmax agents: replacement (paper: orders 1..Dmax) | distinct (always Dmax)
  symmetric_pairs: false    # true: order-2 payoffs (f_ij + f_ji) / 2, DCG's (rank 2K)
  cp_root: true              # signed k-th root per CP slot; false: raw products (paper's code)
  v_shared_rnn: false        # true: V's TD gradients train the RNN too (one optimiser, one clip)
  td_over_weight: 1.0        # the paper's MSE; < 1: optimistic (TD errors where Q_tot > target weigh less)
  td_over_weight_finish: null # anneal td_over_weight linearly to this (null: constant) ...
  td_over_anneal_start: 300000  # ... from this env step ...
  td_over_anneal_steps: 700000  # ... over this many env steps
  td_over_late_weight: null  # from td_over_late_start on, this weight (> 1: pessimistic); null: off
  td_over_late_start: 1000000
  overlap_graph_update: true # graph update in a 2nd thread beside the Q steps (Q as of round start)
replay:
  q_episodes: 500            # DCG's replay: a small replay forgets the bias's reckless catches soon
  updates_per_round: 8       # 2 gradient steps per new episode (default.yaml: 1)
eval:
  factor_fraction: 1.0       # evaluation draws C(N, Dmax) uniform factors: 84 (training: 25)
