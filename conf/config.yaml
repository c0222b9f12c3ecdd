# Default scenario. Override on the command line, e.g. `python -m hsuav_torch.run sim.duration=10`.
defaults:
  - vehicle: light
  - uncertainty: none
  - actuator: default
  - _self_

seed: 0

scenario:
  name: open_loop_trim
  mach: 15.0
  altitude: 33528.0   # m, 110,000 ft

sim:
  duration: 4.0       # s
  dt: 0.002           # s, plant step
  log_dt: 0.01        # s
  batch_size: 1
  device: cpu
  dtype: float64

hydra:
  run:
    dir: runs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: runs/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
