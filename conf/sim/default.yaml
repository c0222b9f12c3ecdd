dt: 0.002          # s, plant RK4 step
duration: null     # s; null: the scenario's duration
batch_size: 1
device: cpu
dtype: float64
log_dt: 0.02       # s between logged samples (0: no trajectory logging)
integrator: rk4
compile: false     # fast path: torch.compile the plant step
progress: true     # tqdm bar when run in a terminal
