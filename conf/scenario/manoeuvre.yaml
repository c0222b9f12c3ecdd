# Attitude mode: alpha steps and a sine about trim, bank reversals of +-15 deg (hsuav_torch/sim/scenarios.py).
name: manoeuvre
mach: 15.0
altitude: 33528.0
duration: 30.0
params: {}
