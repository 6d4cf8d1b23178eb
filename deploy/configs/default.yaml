# Defaults: the paper's HO-Predator-Prey settings for DDFG (reference-notes.md).
# Layering: default <- envs/<env.name> <- algos/<algo.name> <- --config FILE <- key=value.
run:
  mode: processes            # local | processes | ray
  dir: null                  # run directory; default runs/<run.id>
  id: null                   # run id (Zenoh key prefix); default <algo>-<env>-<seed>-<time>
  seed: 0
  total_env_steps: 2000000
  num_actors: 2
  envs_per_actor: 16
  torch_threads: 1           # learner threads in local mode
  progress: true             # the launcher's progress line on stderr (plain lines off a tty)
  learner_restarts: 3        # processes mode: restarts of a learner killed by a signal
  stagger_episodes: true     # cut each env's first episode at a different length: a steady stream
env:
  name: hopp
  grid_size: 10
  n_agents: 9
  n_prey: 6
  n_catchers: 3
  penalty: -1.0              # p: per prey with 1..n_catchers-1 catchers
  time_penalty: 0.0          # r: per step
  max_steps: 200
  obs_radius: 2
  capture_neighbourhood: 8
  catch_neighbourhood: 8
  mask_occupied: true        # false: only walls are masked (moves into agents/prey just fail)
  factory: null              # env.name=pettingzoo: "package.module:function"
  kwargs: {}                 # extra keyword arguments for the env
algo:
  name: ddfg
  graph_policy: random       # random (uniform: the paper's published runs) | learned | full | none
  max_order: 3               # Dmax
  n_factors: null            # M; null = floor(C(N, Dmax) * factor_fraction)
  factor_fraction: 0.3
  cp_rank: 1                 # K
  hidden_dim: 64
  qtot_scaling: mean         # mean (per order, summed over orders) | sum
  maxplus_iterations: 4
  maxplus_damping: 0.0
  maxplus_variant: exact     # | paper_code (released code's rule, slow) | paper_code_acting
  hyper_condition: state     # state | obs_embed
  hyper_hidden: 64
  graph_embed: 32
  agent_id: true
  last_action: true
  rnn_encoder: fc            # fc | fc2_ln: twice Linear+ReLU+LayerNorm before the GRU (paper's code)
  orthogonal_init: false     # orthogonal init of the agent network (paper's code)
  act_on_raw_hidden: false   # true: act on the raw GRU state, train on the normed (paper's code)
  gamma: 0.98
  lr_q: 0.001
  lr_v: 0.0005
  lr_graph: 0.00001
  graph_init_gain: 0.0       # logit layer init x this; 0: exactly uniform (paper's code: 0.01)
  graph_train_start: 0       # env steps before the graph policy trains (paper's code: never)
  adam_eps: 0.00001
  grad_clip_q: 10.0
  grad_clip_graph: 0.5
  gae_lambda: 0.97
  ppo_clip: 0.2
  ppo_epochs: 10
  entropy_coef: 0.01
  epsilon_start: 1.0
  epsilon_finish: 0.05
  epsilon_anneal_steps: 50000
  target_update_episodes: 200
  reward_normalisation: true
  reward_norm_mode: running_scale  # | replay_standardise: (r - mean)/std over the Q replay now
  time_limit_terminal: false # true: the step limit ends the TD target (paper's code)
  cp_root: true              # signed k-th root per CP slot; false: raw products (paper's code)
  v_shared_rnn: false        # true: V's TD gradients train the RNN too (one optimiser, one clip)
  td_over_weight: 0.1        # optimistic Q loss: TD errors where Q_tot > target weigh 0.1 (1: the paper's MSE)
  td_over_weight_finish: 1.0 # anneal td_over_weight linearly to this (null: constant) ...
  td_over_anneal_start: 300000  # ... from this env step ...
  td_over_anneal_steps: 700000  # ... over this many env steps (1M on: the paper's MSE)
  overlap_graph_update: true # graph update in a 2nd thread beside the Q steps (Q as of round start)
  # family-specific (an error to change for another algo.name; see README)
  mixing_embed: 32           # qmix, cw_qmix, ow_qmix, qplex, qtran: mixer width
  hypernet_embed: 64         # ... and its hypernetworks' hidden width
  central_embed: 256         # cw_qmix, ow_qmix: unrestricted central Q*
  wqmix_alpha: 0.1           # cw_qmix, ow_qmix: weight outside the "good" set
  qtran_opt_weight: 1.0      # qtran
  qtran_nopt_weight: 0.1     # qtran
  qplex_heads: 4             # qplex: attention heads for lambda
  sopcg_graph: tree          # sopcg: tree | matching
  casec_edge_fraction: 0.3   # casec: edges kept, by payoff variance
  casec_sparsity_coef: 0.0001  # casec: variance sparsity loss
  lr_actor: 0.0005           # maddpg (critic: lr_q)
  maddpg_tau: 0.01           # maddpg: soft target rate
  gumbel_temperature: 1.0    # maddpg
  maddpg_action_reg: 0.001   # maddpg
replay:
  q_episodes: 5000           # episodic Q replay capacity
  graph_episodes: 8          # on-policy graph buffer: the last K episodes
  batch_episodes: 8          # episodes per gradient step
  update_every_episodes: 4   # one update round per this many new episodes
  updates_per_round: 4       # gradient steps per round
  warmup_episodes: 0         # no update before the Q replay holds this many (paper's code: 32)
eval:
  every_env_steps: 2000
  episodes: 10
  graph: sample              # eval graph: sample | most_probable | mode | topk (paper's code)
  background: true           # evaluate in a thread beside training (weights of when it was due)
transport:
  listen: tcp/127.0.0.1:7447  # learner's Zenoh endpoint (processes/ray); null under a router
  connect: null              # actors connect here; null = transport.listen
  user: null                 # Zenoh user/password auth (connecting side)
  password: null
  dictionary_file: null      # listening side of the auth: lines of user:password
  tls: {}                    # Zenoh transport/link/tls settings for tls/ endpoints
  connect_deadline_s: 60.0   # retry an unreachable endpoint this long, then fail
metrics:
  port: 9100
checkpoint:
  every_s: 300
  keep_q_buffer: false
