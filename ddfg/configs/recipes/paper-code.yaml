# The paper's released code as it trained HO-Predator-Prey, as settings (read from that code:
# ../shared/reference-notes.md; the Q path is that of 914fbee, the commit behind the
# published curves). Use: ddfg train --config deploy/configs/recipes/paper-code.yaml
run:
  mode: local                # one env, stepped synchronously, training in between
  envs_per_actor: 1
  stagger_episodes: false
env:
  catch_neighbourhood: 4     # catch available with a prey in an orthogonal cell
  mask_occupied: false       # only walls are masked; a move into an agent or prey fails
algo:
  td_over_weight: 1          # the plain MSE Q loss (no optimism, no anneal)
  graph_policy: learned      # near-uniform (logits x 0.01) and never trained on HO-PP
  graph_init_gain: 0.01
  graph_train_start: 1000000000000
  agent_id: false            # the agent network sees the observation only
  last_action: false
  rnn_encoder: fc2_ln        # twice Linear + ReLU + LayerNorm, GRU, LayerNorm
  orthogonal_init: true
  act_on_raw_hidden: true    # acts on the raw GRU state, trains on the LayerNorm'd one
  reward_norm_mode: replay_standardise  # (r - mean) / std over the Q replay, every sample
  time_limit_terminal: true  # the 200-step limit is terminal in the TD target
  cp_root: false             # raw rank-1 products (914fbee)
  v_shared_rnn: true         # V's TD gradients train the RNN, one optimiser (914fbee)
  maxplus_variant: paper_code  # factor messages first, over all partner actions; anytime
                             # from iteration 1 (not an exact maximiser: see experiments/log.md)
  cp_rank: 1                 # rank-1 CP heads
  explore_bias_std: 0.0      # epsilon-greedy only
replay:
  q_episodes: 5000
  updates_per_round: 4
  warmup_episodes: 32        # 32 episodes owed no update: the first round after episode 36
eval:
  graph: topk                # each factor's 3 most probable agents
