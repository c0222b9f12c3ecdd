# Default experiment: the manoeuvre scenario in attitude mode with MLP approximators in every step.
# Override on the command line, e.g. `python -m hsuav_torch.run approximator=rbf uncertainty=moderate`.
defaults:
  - base_config
  - vehicle: light
  - uncertainty: none
  - actuator: default
  - controller: paper
  - approximator: mlp
  - scenario: manoeuvre
  - sim: default
  - logger: tensorboard
  - faults: none
  - ablation: none
  - _self_

seed: 0

hydra:
  run:
    dir: runs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: runs/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}_${hydra.job.override_dirname}
  job:
    chdir: false
    config:
      override_dirname:
        exclude_keys: [sim.device, sim.progress]
  callbacks:
    # Ctrl-C / SIGTERM on a sweep: every job stops after its current period and writes its partial results.
    sweep_interrupt:
      _target_: hsuav_torch.experiment.callbacks.SweepInterrupt
