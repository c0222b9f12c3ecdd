# Flight-path mode, longitudinal and lateral-directional at once: gamma 0 -> 0.75 deg over 2-14 s, heading
# 0 -> 1 deg over 5-35 s (about 15 deg of bank at Mach 15), speed held; sideslip steps only if given (a doublet in
# the banked climb departs the vehicles: docs/results.md) (hsuav_torch/sim/scenarios.py, ClimbTurnParams). Timing and amplitudes are ours.
name: climb_turn
mach: 15.0
altitude: 33528.0
duration: 40.0
# scenario.params (schema: ClimbTurnParams; an unknown name, a wrong type or a bad value fails at start-up naming
# scenario.params.<name>). Empty: every parameter at its default.
#   gamma_final_deg  float, deg                     default 0.75
#   gamma_ramp       [t0, t1] (s), 0 <= t0 < t1     default [2.0, 14.0]
#   chi_final_deg    float, deg                     default 1.0
#   chi_ramp         [t0, t1] (s), 0 <= t0 < t1     default [5.0, 35.0]
#   beta_steps_deg   list of [t (s), beta (deg)]    default [] (beta = 0)
params: {}
