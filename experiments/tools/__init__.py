"""The notebook's tools: the arm runner (arm.sh), branching a run, statistics and tables
from run dirs, the study archives of experiments/results (``results``) and the figures and
tables of experiments/README.md regenerated from them (``figures``)."""
