# Surface actuators (hsuav_torch/vehicle/actuators.py for sources).
tau: 0.018
max_deflection_deg: 20.0
max_rate_deg_s: 573.0
