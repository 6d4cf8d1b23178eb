# CASEC: per step the edges of largest payoff variance, max-sum on that sparse graph, and
# the payoff-variance sparsity loss.
algo:
  name: casec
  cp_rank: 1
  maxplus_iterations: 4
  maxplus_damping: 0.0
  casec_edge_fraction: 0.3  # M = max(1, round(0.3 * N(N-1)/2)) edges kept (11 for N=9)
  casec_sparsity_coef: 1.0e-4  # weight of the sparsity loss
