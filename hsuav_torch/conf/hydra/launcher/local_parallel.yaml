# Local parallel sweep with hydra-joblib-launcher: one process per job, all cores.
# Usage: python -m hsuav_torch.run -m hydra/launcher=local_parallel approximator=rbf,mlp seed=0,1,2
defaults:
  - joblib
n_jobs: -1
