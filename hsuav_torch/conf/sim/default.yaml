dt: 0.002          # s, plant RK4 step
duration: null     # s; null: the scenario's duration
batch_size: 1
device: cpu
dtype: float64
log_dt: 0.02       # s between logged samples (0: no trajectory logging)
integrator: rk4
approximation_metrics: true  # Delta_i (true lumped uncertainty) against N_i each period: metrics, signals
compile: auto      # fast path (a compiled period kept on disk): auto (when on disk or it pays), true, false
progress: true     # a tqdm bar on a terminal, else a log line every progress_interval_s
progress_interval_s: 30.0  # s of wall time between progress log lines when stderr is not a terminal
envelope:          # an environment leaving it counts as diverged: frozen, reported
  alpha_max_deg: 30.0
  beta_max_deg: 20.0
  rate_max_rad_s: 3.0
  mach_min: 2.0
  mach_max: 30.0
  altitude_min: 0.0
  altitude_max: 86000.0
