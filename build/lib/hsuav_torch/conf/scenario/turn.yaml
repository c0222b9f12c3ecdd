# Flight-path mode: level heading change 0 -> 1 deg over 30 s (about 15 deg of bank at Mach 15).
name: turn
mach: 15.0
altitude: 33528.0
duration: 40.0
# scenario.params (schema: TurnParams in hsuav_torch/sim/scenarios.py; an unknown name, a wrong type
# or a bad value fails at start-up naming scenario.params.<name>). Empty: every parameter at its default.
#   chi_final_deg    float, deg                     default 1.0
#                    heading change at the end of the ramp (the ramp starts from 0)
#   ramp_start       float, s, >= 0                 default 2.0
#                    time the heading ramp starts
#   ramp_end         float, s, > ramp_start         default 32.0
#                    time the ramp reaches chi_final_deg, held from then on
# e.g. +scenario.params.ramp_end=22.0
params: {}
