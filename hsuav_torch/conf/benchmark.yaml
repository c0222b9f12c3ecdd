# The architecture benchmark (hsuav-bench, make benchmark; hsuav_torch/experiment/benchmark.py): every case below x
# every registered approximator (hsuav_torch/approximators APPROXIMATORS, read at run time) and the baselines, the
# seeds batched into one grid run per case x architecture x ranking. Declared before any result; docs/benchmark.md is
# written from the runs. Schema and meaning of every key: hsuav_torch/experiment/benchmark.py, BenchmarkConfig.

# Monte-Carlo: environments per seed (sim.batch_size) x the seeds of one grid run (+grid.seed=[...]).
seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
batch_size: 1
dtype: float64
# sim.compile. A compiled period's structure includes the vehicle preset, the controller's limits and the family's
# error terms (Python numbers of the period: hsuav_torch/_lowering.py, structure_key), so the cases share them: one
# vehicle and one set of limits, both families on one plant. The noise amplitudes are tensors (noise off is the same
# sensor-fault block at zero amplitude), so the compiles are one per architecture, not per case or noise setting.
compile: true
log_dt: 0.02         # s, sim.log_dt: the logged Lyapunov value the ultimate-bound fit reads
# sim.feasibility.margin_deg: the surface travel a trim must leave for the transients (3 deg, the package's default,
# sim.feasibility in hsuav_torch/experiment/config.py). The flights do not depend on it (infeasible vehicles are
# flown and left out of the statistics), so docs/benchmark.md re-screens the same vehicles at report_margins_deg and
# states each case's conclusion again with the vehicles that margin keeps.
margin_deg: 3.0
report_margins_deg: [1.0, 3.0]
# Baselines: flown in every ranking's table; `reference` is the one the paired differences are taken against.
baselines: [none, bias]
reference: bias
# Registered approximators left out of the benchmark (none: every one with a conf/approximator/<name>.yaml).
exclude: []
# The noise factor: each case is flown without and with sensor noise (the package's faults=sensor without its alpha
# bias). "off" is the same faults block with the noise at zero (bit-identical to no faults).
noise:
  "off": ["faults=sensor", "faults.sensor_noise={alpha:0.0,beta:0.0,mu:0.0,p:0.0,q:0.0,r:0.0}",
          faults.sensor_bias.alpha=0.0]
  "on": ["faults=sensor", faults.sensor_bias.alpha=0.0]
# The uncertainty families. moderate (conf/uncertainty/moderate.yaml: +-20 % aerodynamics, +-10 % mass and inertia) is
# flown as the structured family's errors at zero amplitude with moderate's ranges: the same vehicles bit for bit
# (every draw is keyed by seed, environment and name), and the structure of the structured family's plant, so that
# both families share one compiled period per architecture.
families:
  moderate: [uncertainty=structured, +uncertainty.ranges.aero=0.2, uncertainty.ranges.mass=0.1,
             uncertainty.ranges.inertia=0.1, uncertainty.ranges.x_cg=0.0, uncertainty.errors.dCm_alpha=0.0,
             uncertainty.errors.dCm_alpha2=0.0, uncertainty.errors.dCm_bump=0.0, uncertainty.errors.dCm_q=0.0,
             uncertainty.errors.dCl_beta=0.0, uncertainty.errors.dCn_beta=0.0, uncertainty.errors.dCn_r=0.0,
             uncertainty.errors.control_loss=0.0]
  structured: [uncertainty=structured]
# Pre-declared primary metrics (compare's metrics.json names), the first ranks the leaderboard (lower is better).
# The tracking metric is the case's `tracking` key (alpha_rms_deg in attitude mode, gamma_rms_deg in flight-path).
primary: [mu_rms_deg, rate_rms_deg_s, n3_error_ratio]
# Rankings side by side. default: every architecture's own gains (conf/approximator/<name>.yaml). matched: adaptation
# gains scaled so that Gamma_w |S(0)|^2 equals the reference's Gamma_w in every step (and Gamma_v, Gamma_c, Gamma_s
# by the same factor), the robust gain at X = 0 set to the reference's by eta (benchmark_gains.py). A ranking of
# kind `overrides` flies its Hydra overrides on top of the defaults, e.g. {name: normalized, kind: overrides,
# overrides: [ablation=normalized]}.
rankings:
  - {name: default, kind: default}
  - {name: matched, kind: matched}
# The ideal approximation error eps* (hsuav_torch/analysis/ideal_error.py): fitted offline to Delta sampled every
# `every` controller periods along an eager closed-loop run of each case x architecture (noise off, default gains,
# seed `seed`, `batch_size` environments, the case's first `duration_s` seconds: the fit needs the telemetry only an
# eager run records, ~8 ms per period on 2 cores, so it covers the first commands, not the whole run); the grid runs'
# RMS(N - Delta) over the whole run and every vehicle stands beside it.
# max_iter: L-BFGS iterations of the nonlinear fits (MLP, fully tuned RBF, deep): a bound from above on eps*.
ideal_error: {seed: 0, batch_size: 1, duration_s: 3.0, every: 5, max_iter: 100}
# uncertainty family x scenario x vehicle. Trim at Mach 15 (docs/results/trim/trim.md): light trims alpha -1..2.58 deg,
# takeoff -1..5.44 deg, light_cg_at_mrc (a documented departure from the data) -1..12 deg. The manoeuvre (alpha
# +-0.25 deg about trim) trims on all three, the envelope (alpha 1.5-3.0 deg absolute) on takeoff and
# light_cg_at_mrc. Flown: the take-off vehicle for every case, with experiment=envelope's alpha limits (0.5-3.5 deg,
# which hold the manoeuvre's 2.32-2.82 deg too): family x scenario on one vehicle, and one compiled structure. Each
# other vehicle is another structure (its mass and inertia are numbers of the period: 10 more compiles per noise
# setting, ~8 min, and ~8 min of flight per case) and is left out of the 45-minute target: manoeuvre x light,
# manoeuvre x light_cg_at_mrc, envelope x light_cg_at_mrc (add them here: the command flies what is declared).
cases:
  - name: moderate_manoeuvre_takeoff
    family: moderate
    scenario: manoeuvre
    vehicle: takeoff
    duration_s: 20.0
    tracking: alpha_rms_deg
    # eps*: fitted on the envelope cases only (an eager fit is ~20 s per architecture: 7 min per case)
    ideal: false
    reason: alpha steps of +-0.25 deg about trim and a sine from 18 s (20 s, as docs/results.md's studies) under +-20 %
      aerodynamics, +-10 % mass and inertia; bank reversals of +-10 deg, as the envelope flies them, not the
      manoeuvre's +-15 deg, which the take-off vehicle does not fly (with the MLP, the 9 feasible moderate vehicles
      of seeds 0-9 all left the alpha envelope, 8 of them 2.7-3.7 s after the reversal at 12 s; at +-10 deg none)
    overrides: [controller.alpha_min_deg=0.5, controller.alpha_max_deg=3.5,
                "+scenario.params.mu_steps_deg=[[4.0,10.0],[12.0,-10.0],[20.0,10.0],[26.0,0.0]]"]
  - name: structured_manoeuvre_takeoff
    family: structured
    scenario: manoeuvre
    vehicle: takeoff
    duration_s: 20.0
    tracking: alpha_rms_deg
    # eps*: fitted on the envelope cases only (an eager fit is ~20 s per architecture: 7 min per case)
    ideal: false
    reason: the same flight under the structured family (errors the nominal model lacks, whose shape changes with
      alpha), which unconfounds the family from the scenario
    overrides: [controller.alpha_min_deg=0.5, controller.alpha_max_deg=3.5,
                "+scenario.params.mu_steps_deg=[[4.0,10.0],[12.0,-10.0],[20.0,10.0],[26.0,0.0]]"]
  - name: moderate_envelope_takeoff
    family: moderate
    scenario: envelope
    vehicle: takeoff
    duration_s: 20.0
    tracking: alpha_rms_deg
    reason: alpha 1.5-3.0 deg absolute, a sideslip doublet and bank reversals of +-10 deg (every step within 20 s; the
      sine is the long case's) under the moderate family, which unconfounds the scenario from the family
    overrides: [controller.alpha_min_deg=0.5, controller.alpha_max_deg=3.5]
  - name: structured_envelope_takeoff
    family: structured
    scenario: envelope
    vehicle: takeoff
    duration_s: 20.0
    tracking: alpha_rms_deg
    reason: experiment=envelope, the study where every approximator left 93-97 % of Delta3
    overrides: [controller.alpha_min_deg=0.5, controller.alpha_max_deg=3.5]
  - name: structured_envelope_long_takeoff
    family: structured
    scenario: envelope
    vehicle: takeoff
    duration_s: 300.0
    tracking: alpha_rms_deg
    long: true
    # eps*: the eager fit would cover only the first seconds, the short case's; the grid run's RMS(N - Delta) is there
    ideal: false
    # noise off and the default gains only: each job is ~80 s (150,000 periods); the noise setting would add 10 jobs
    # (~13 min) and the matched ranking 8 (~11 min): the short cases measure both
    noise: ["off"]
    rankings: [default]
    reason: the long case, Delta changing along the run - after the envelope's steps, its alpha sine of +-0.75 deg about
      2.25 deg (1.5-3.0 deg, the take-off vehicle's trimmable range with the margin) for 278 s, about 46 periods, so
      the trim deflection and the aerodynamic errors the approximators must learn sweep their range throughout - and
      long against the leakage time constants 1/(Gamma sigma) of 10-100 s, for the ultimate bound and the time
      outside Omega
    overrides: [controller.alpha_min_deg=0.5, controller.alpha_max_deg=3.5]
