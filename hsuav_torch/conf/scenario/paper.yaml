# Flight-path mode IN THE SPIRIT of the paper's Figs. 1-7: the paper gives only its gains (k, sigma, eta), no
# initial condition, command, duration or uncertainty; this gamma (the paper's theta) ramp 0 -> 1 deg, heading held,
# beta = 0, is our choice. Nothing excites p, beta, r here: see climb_turn for lateral-directional tracking.
name: paper
mach: 15.0
altitude: 33528.0
duration: 30.0
# scenario.params (schema: PaperParams in hsuav_torch/sim/scenarios.py; an unknown name, a wrong type
# or a bad value fails at start-up naming scenario.params.<name>). Empty: every parameter at its default.
#   gamma_final_deg  float, deg                     default 1.0
#                    flight-path angle at the end of the ramp (the ramp starts from 0)
#   ramp_start       float, s, >= 0                 default 2.0
#                    time the gamma ramp starts
#   ramp_end         float, s, > ramp_start         default 17.0
#                    time the ramp reaches gamma_final_deg, held from then on
# e.g. +scenario.params.gamma_final_deg=0.5
params: {}
