# DCG: deep coordination graph on the fixed full pairwise graph (utilities / |V|, symmetric
# payoffs / |E|), greedy joint action by max-plus. The common settings are default.yaml's.
algo:
  name: dcg
  cp_rank: 1             # low-rank payoffs (rank K per direction; the symmetric table has rank 2K)
  maxplus_iterations: 8  # DCG's message rounds (anytime)
  maxplus_damping: 0.0
replay:
  q_episodes: 500  # DCG's replay buffer (reference-notes); the paper's runs used 5000
