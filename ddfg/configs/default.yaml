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
  actor_resources: {}        # ray mode: custom resources each actor needs, e.g. {ddfg_actor_node: 1}
env:
  # the settings every env reads; each env's own are in envs/<env.name>.yaml
  name: hopp
  n_agents: 9
  max_steps: 200             # the episode limit (a truncation: bootstrapped)
  kwargs: {}                 # extra keyword arguments for the env
algo:
  # the settings every family reads; each family's own are in algos/<algo.name>.yaml
  name: ddfg
  hidden_dim: 64
  agent_id: true
  last_action: true
  rnn_encoder: fc            # fc | fc2_ln: twice Linear+ReLU+LayerNorm before the GRU (paper's code)
  orthogonal_init: false     # orthogonal init of the agent network (paper's code)
  act_on_raw_hidden: false   # true: act on the raw GRU state, train on the normed (paper's code)
  gamma: 0.98
  lr_q: 0.001
  adam_eps: 0.00001
  grad_clip_q: 10.0
  epsilon_start: 1.0
  epsilon_finish: 0.05
  epsilon_anneal_steps: 50000
  explore_bias_std: 0.0     # per-episode action-bias exploration (ddfg, mixers; 0: off)
  explore_bias_prob: 1.0    # the share of training episodes that get a bias
  explore_bias_anneal_start: 0  # env step the bias starts falling to 0 from
  explore_bias_anneal_steps: 0  # over this many env steps (0: constant)
  target_update_episodes: 200
  reward_normalisation: true
  reward_norm_mode: running_scale  # | replay_standardise: (r - mean)/std over the Q replay now
  time_limit_terminal: false # true: the step limit ends the TD target (paper's code)
replay:
  q_episodes: 5000           # episodic Q replay capacity (ddfg, dcg: 500, their algos/ layer)
  graph_episodes: 8          # on-policy graph buffer: the last K episodes
  batch_episodes: 8          # episodes per gradient step
  update_every_episodes: 4   # one update round per this many new episodes
  updates_per_round: 4       # gradient steps per round (ddfg: 8)
  warmup_episodes: 0         # no update before the Q replay holds this many (paper's code: 32)
  persist: auto              # Q replay on disk in run_dir/replay: auto (not local) | true | false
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
logging:
  tensorboard: true         # event files in <run.dir>/tensorboard (tensorboard --logdir runs)
  wandb: false              # a Weights & Biases run (offline unless an API key is set)
  wandb_project: ddfg
  wandb_entity: null
  wandb_mode: auto          # auto | online | offline
checkpoint:
  every_s: 300
  keep_q_buffer: false
learner:
  device: cpu                # cpu | cuda | cuda:N: where the learner trains (actors: CPU)
