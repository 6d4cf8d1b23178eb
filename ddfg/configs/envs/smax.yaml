# SMAX (jaxmarl; pip install 'ddfg[smax]'): SMAC-like battles against SMAX's heuristic enemy.
# Maps of the paper that SMAX can build: 3s5z, 5m_vs_6m, 8m_vs_9m (not 1c3s5z, MMM2).
env:
  name: smax
  max_steps: 100             # SMAX's episode limit
  kwargs: {map_name: 3s5z}
