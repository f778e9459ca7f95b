# Sweep jobs as parallel local processes (joblib): hydra/launcher=local. On a 2-core
# laptop keep n_jobs=1 (two trainings at once run at a quarter of the speed each).
defaults:
  - joblib

n_jobs: 1
