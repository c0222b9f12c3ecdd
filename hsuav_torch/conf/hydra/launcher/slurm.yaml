# A SLURM cluster through hydra-submitit-launcher; adjust partition and resources to your site.
# Usage: python -m hsuav_torch.run -m hydra/launcher=slurm sim.device=cuda sim.batch_size=4096 approximator=rbf,mlp seed=0,1,2
defaults:
  - submitit_slurm
partition: null
timeout_min: 60
nodes: 1
tasks_per_node: 1
cpus_per_task: 4
gpus_per_node: 1
mem_gb: 16
array_parallelism: 64
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
