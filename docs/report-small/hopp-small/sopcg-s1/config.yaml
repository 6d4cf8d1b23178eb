run:
  mode: processes
  dir: /work/main/runs/sweeps/hopp-small/sopcg-s1
  id: sopcg-hopp-s1-20261220-230835
  seed: 1
  total_env_steps: 500000
  num_actors: 2
  envs_per_actor: 16
  torch_threads: 1
  progress: false
  learner_restarts: 3
  stagger_episodes: true
env:
  name: hopp
  n_agents: 9
  max_steps: 200
  kwargs: {}
  grid_size: 10
  n_prey: 6
  n_catchers: 3
  penalty: -1.0
  time_penalty: 0.0
  obs_radius: 2
  capture_neighbourhood: 8
  catch_neighbourhood: 8
  mask_occupied: true
  invalid_action: stay
algo:
  name: sopcg
  hidden_dim: 64
  agent_id: true
  last_action: true
  rnn_encoder: fc
  orthogonal_init: false
  act_on_raw_hidden: false
  gamma: 0.98
  lr_q: 0.001
  adam_eps: 1.0e-05
  grad_clip_q: 10.0
  epsilon_start: 1.0
  epsilon_finish: 0.05
  epsilon_anneal_steps: 50000
  explore_bias_std: 0.0
  explore_bias_prob: 1.0
  explore_bias_anneal_start: 0
  explore_bias_anneal_steps: 0
  target_update_episodes: 200
  reward_normalisation: true
  reward_norm_mode: running_scale
  time_limit_terminal: false
  cp_rank: 1
  sopcg_graph: tree
replay:
  q_episodes: 5000
  graph_episodes: 8
  batch_episodes: 8
  update_every_episodes: 4
  updates_per_round: 4
  warmup_episodes: 0
eval:
  every_env_steps: 2000
  episodes: 10
  graph: sample
  background: true
transport:
  listen: tcp/127.0.0.1:7700
  connect: null
  user: null
  password: null
  dictionary_file: null
  tls: {}
  connect_deadline_s: 60.0
metrics:
  port: 9300
checkpoint:
  every_s: 300.0
  keep_q_buffer: true
learner:
  device: cpu
