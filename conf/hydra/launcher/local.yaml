# Sweep jobs as parallel local processes (joblib): hydra/launcher=local. Each job gets
# cores / n_jobs torch threads (deepsight.sweep.job_threads): jobs that each spin a thread
# per core on shared cores run several times slower (python -m deepsight.bench.threads). On
# a 2-core laptop n_jobs=2 then runs about as fast as one job at a time, not faster.
defaults:
  - joblib

n_jobs: 1
