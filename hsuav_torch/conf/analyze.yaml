# The open-loop modes report: `python -m hsuav_torch.analyze` (hsuav-analyze). Schema: hsuav_torch.analyze.AnalyzeConfig.
# Reuses the vehicle and uncertainty groups of hsuav-run, e.g. `hsuav-analyze vehicle=takeoff uncertainty=moderate`.
# report=closed_loop linearises hsuav-run's closed loop (its config with closed_loop.run overrides) at the trim.
defaults:
  - analyze_base
  - vehicle: light
  - uncertainty: none
  - _self_

seed: 0

hydra:
  run:
    dir: runs/analyze/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: runs/analyze/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}_${hydra.job.override_dirname}
  job:
    chdir: false
  help:
    app_name: hsuav-analyze
    header: |-
      hsuav-analyze: the winged-cone's open-loop modes. Trims and linearises the vehicle (torch.func.jacfwd),
      classifies short period, phugoid, height mode, Dutch roll, roll subsidence and spiral by participation
      factors, at one condition, over uncertainty samples and over a sweep (root locus). Writes modes.md,
      modes.json, linear_model.npz (12 states), linear_model_reduced.npz (the 9 of the tables) and figures/
      (root_locus.png; real_parts.png with a sweep) to the run directory and prints modes.md.
    footer: |-
      Examples:
        hsuav-analyze                                         nominal light vehicle, Mach 15, 33,528 m, sweep over Mach
        hsuav-analyze uncertainty=moderate samples=64         plus the spread over 64 uncertain vehicles
        hsuav-analyze sweep.variable=altitude 'sweep.values=[25000,30000,33528,40000]' sweep.against=alpha
        hsuav-analyze vehicle=light_cg_at_mrc sweep.variable=none
        hsuav-analyze control=require                         fail unless python-control is installed
        hsuav-analyze report=closed_loop                      the closed loop linearised: eigenvalues, margins, sweeps
        hsuav-analyze report=closed_loop 'closed_loop.run=["scenario=paper"]' closed_loop.weights=off
        hsuav-analyze report=trim uncertainty=moderate        the alpha range the elevons trim, per preset and sample
      'hsuav-analyze --cfg job' prints the resolved config; docs/analysis.md explains the method and the tables.
    template: |-
      ${hydra.help.header}

      Usage: hsuav-analyze [group=option ...] [key=value ...]

      == Config groups ==
        vehicle       the preset: light (default), takeoff, light_cg_at_mrc
        uncertainty   per-environment parameter uncertainty: none (default), moderate

      == Keys ==
        samples (64), seed (0), condition.{mach, altitude, gamma_deg, bank_deg},
        sweep.{variable: mach|altitude|gamma_deg|bank_deg|none, values, against: value|alpha, uncertainty},
        outputs (rows of C, D), control (auto|require|off), figures, device,
        report (modes|closed_loop|all),
        closed_loop.{run: hsuav-run overrides, weights: init|off|adapted, adapt_s, channels,
                     sweep: {k2|k3|tau2|tau3|actuator_tau: [values]}, step_deg, step_s}

      ${hydra.help.footer}
