# SMAC on StarCraft II (oxwhirl's smac package and the game; see ddfg/envs/smac.py).
# The episode limit is the map's own; battle_won is kept per episode.
env:
  name: smac
  kwargs: {map_name: 3s5z}   # StarCraft2Env arguments (3s5z, 5m_vs_6m, 1c3s5z, 8m_vs_9m, MMM2)
