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
  # A preset of several groups at once (conf/experiment/, `# @package _global_`), e.g. experiment=envelope.
  - experiment: null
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
        exclude_keys: [sim.device, sim.progress, sim.progress_interval_s]
  callbacks:
    # Ctrl-C / SIGTERM on a sweep: every job stops after its current period and writes its partial results.
    sweep_interrupt:
      _target_: hsuav_torch.experiment.callbacks.SweepInterrupt
    # At a sweep's end: a warning when jobs come out identical to round-off (metrics.json's warnings, the log).
    sweep_warnings:
      _target_: hsuav_torch.experiment.callbacks.SweepWarnings
  help:
    app_name: hsuav-run
    header: |-
      hsuav-run: dynamic surface backstepping control with neural approximators tuned by adaptive laws, on the
      6-DOF winged-cone hypersonic vehicle, for one flight or a batched Monte-Carlo set. Each run writes
      metrics.json, trajectory.npz, the paper's figures and TensorBoard events to its run directory.
    footer: |-
      Examples:
        hsuav-run                                            the default scenario (manoeuvre, MLP, B = 1)
        hsuav-run approximator=rbf uncertainty=moderate sim.batch_size=64
        hsuav-run -m hydra/launcher=local_parallel approximator=none,rbf,rbf_full,mlp seed=0,1 logger=none
        hsuav-run +grid.controller.k2=[8,11,14] +grid.approximator.loop3.gamma_w=[3,10] sim.batch_size=32
                                                             a gain grid in one batched run (6 points x 32)
        hsuav-compare runs/multirun/<date>/<time>            compare a sweep
        hsuav-plot runs/<date>/<time> --format pdf           redraw a run's figures
      'hsuav-run --cfg job' prints the whole resolved config; the README, docs/ and the docstrings of
      hsuav_torch/experiment/config.py describe every key. tensorboard --logdir runs shows the runs.
    template: |-
      ${hydra.help.header}

      Usage: hsuav-run [group=option ...] [key=value ...]     (a sweep: -m and comma-separated values)

      == Config groups ==  (each option is a file, hsuav_torch/conf/<group>/<option>.yaml, whose comment says what it is)
        approximator  the approximator of every backstepping step:
                      ${hsuav_options:approximator}
        scenario      the commands, in attitude or flight-path mode:
                      ${hsuav_options:scenario}
        uncertainty   per-environment parameter uncertainty:
                      ${hsuav_options:uncertainty}
        experiment    presets of several groups at once:
                      ${hsuav_options:experiment}
        vehicle       the vehicle preset:
                      ${hsuav_options:vehicle}
        controller    gains and filters:
                      ${hsuav_options:controller}
        ablation      switch one mechanism off or change it:
                      ${hsuav_options:ablation}
        faults        actuator faults, sensor errors, disturbances:
                      ${hsuav_options:faults}
        actuator      surface lag, position and rate limits:
                      ${hsuav_options:actuator}
        sim           batch size, duration, step, dtype, device, logging rate, compile:
                      ${hsuav_options:sim}
        logger        what a run writes besides metrics.json:
                      ${hsuav_options:logger}
        tune          an Optuna study of the gains (+tune=gains, docs/tuning.md):
                      ${hsuav_options:tune}

      ${hydra.help.footer}
