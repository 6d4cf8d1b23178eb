# SOP-CG: a graph per step from a polynomial-time class (sum of utilities and payoffs),
# solved exactly by dynamic programming; the graph is stored in replay for the target.
algo:
  name: sopcg
  cp_rank: 1
  sopcg_graph: tree  # tree (greedy maximum spanning tree, M = N-1) | matching (M = N//2)
