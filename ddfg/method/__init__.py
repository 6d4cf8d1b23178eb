"""The method's parts, apart from the algorithm families that combine them: max-plus
(``maxplus``, its numba kernel; the released code's rule in ``maxplus_paper_code``), factor
graphs and their value heads (``factors``), the graph policy (``graph_policy``), agent
networks (``networks``), fixed coordination graphs (``coordination``) and the mixing
networks of the value-decomposition baselines (``mixers``)."""
