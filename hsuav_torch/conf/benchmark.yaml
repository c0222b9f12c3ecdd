# The architecture benchmark (hsuav-bench, make benchmark; hsuav_torch/experiment/benchmark.py): every case below x
# every registered approximator (hsuav_torch/approximators APPROXIMATORS, read at run time) and the baselines, the
# seeds batched into one grid run per case x architecture x ranking. Declared before any result; docs/benchmark.md is
# written from the runs. Schema and meaning of every key: hsuav_torch/experiment/benchmark.py, BenchmarkConfig.

# Monte-Carlo: environments per seed (sim.batch_size) x the seeds of one grid run (+grid.seed=[...]).
seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
batch_size: 4
dtype: float64
compile: true        # sim.compile: one compiled period per architecture, reused by every case (same structure)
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
# The noise factor: each case is flown without and with sensor noise. Both settings give the faults block the same
# structure (a sensor-noise table), so that one compiled period serves both: "off" is that table at zero.
noise:
  "off": ["faults=sensor", "faults.sensor_noise={alpha:0.0,beta:0.0,mu:0.0,p:0.0,q:0.0,r:0.0}",
          faults.sensor_bias.alpha=0.0]
  "on": ["faults=sensor", faults.sensor_bias.alpha=0.0]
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
# The ideal approximation error eps* (hsuav_torch/analysis/ideal_error.py): fitted offline to Delta sampled along an
# eager closed-loop run of each case x architecture, noise off, default gains, seed `seed`, `batch_size`
# environments, the case's first `duration_s` seconds (the fit needs the telemetry an eager run records; the grid
# run's metrics give RMS(N - Delta) over the whole run beside it).
ideal_error: {seed: 0, batch_size: 4, duration_s: 10.0, every: 10}
# uncertainty family x scenario x vehicle: every combination that trims (docs/results/trim/trim.md, the trim
# envelope at Mach 15: light trims alpha -1..2.58 deg, takeoff -1..5.44, light_cg_at_mrc -1..12).
cases:
  - name: moderate_manoeuvre_light
    family: moderate
    scenario: manoeuvre
    vehicle: light
    duration_s: 30.0
    tracking: alpha_rms_deg
    reason: the default vehicle; the manoeuvre's +-0.25 deg about trim is what +-20 % aerodynamics leaves trimmable
    overrides: []
  - name: structured_manoeuvre_light
    family: structured
    scenario: manoeuvre
    vehicle: light
    duration_s: 30.0
    tracking: alpha_rms_deg
    reason: the same flight under the structured family, which unconfounds the family from the vehicle and scenario
    overrides: []
  - name: moderate_envelope_takeoff
    family: moderate
    scenario: envelope
    vehicle: takeoff
    duration_s: 30.0
    tracking: alpha_rms_deg
    reason: alpha 1.5-3.0 deg absolute, which only the take-off vehicle trims of the data's presets; the controller's
      alpha limits widened as experiment=envelope does
    overrides: [controller.alpha_min_deg=0.5, controller.alpha_max_deg=3.5]
  - name: structured_envelope_takeoff
    family: structured
    scenario: envelope
    vehicle: takeoff
    duration_s: 30.0
    tracking: alpha_rms_deg
    reason: experiment=envelope, the study where every approximator left 93-97 % of Delta3
    overrides: [controller.alpha_min_deg=0.5, controller.alpha_max_deg=3.5]
  - name: moderate_envelope_long_takeoff
    family: moderate
    scenario: envelope
    vehicle: takeoff
    duration_s: 300.0
    tracking: alpha_rms_deg
    long: true
    reason: the long case, Delta changing along the run - the envelope's alpha sine across 1.5-3.0 deg flown for 278 s
      (about 46 periods, alpha and the trim deflection it needs swept across the whole trimmable range) - long
      against the leakage time constants 1/(Gamma sigma) of 10-100 s, for the ultimate bound and the time outside Omega
    overrides: [controller.alpha_min_deg=0.5, controller.alpha_max_deg=3.5]
  - name: structured_envelope_long_takeoff
    family: structured
    scenario: envelope
    vehicle: takeoff
    duration_s: 300.0
    tracking: alpha_rms_deg
    long: true
    reason: the long case under the structured family
    overrides: [controller.alpha_min_deg=0.5, controller.alpha_max_deg=3.5]
