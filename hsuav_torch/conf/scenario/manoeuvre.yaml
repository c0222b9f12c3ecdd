# Attitude mode: alpha steps and a sine about trim, bank reversals of +-15 deg (hsuav_torch/sim/scenarios.py).
name: manoeuvre
mach: 15.0
altitude: 33528.0
duration: 30.0
# scenario.params (schema: ManoeuvreParams in hsuav_torch/sim/scenarios.py; an unknown name, a wrong type
# or a bad value fails at start-up naming scenario.params.<name>). Empty: every parameter at its default.
#   alpha_steps_deg  list of [t (s), dalpha (deg)]  default [[2.0, 0.25], [10.0, -0.25], [18.0, 0.0]]
#                    alpha command about the nominal trim, piecewise constant: dalpha from t on, 0 before
#                    the first step; times >= 0, non-decreasing
#   alpha_sine_deg   float, deg                     default 0.15
#                    amplitude of the sine added to the alpha command from t = 18 s on
#   sine_period      float, s, > 0                  default 5.0
#                    period of that sine
#   mu_steps_deg     list of [t (s), mu (deg)]      default [[4.0, 15.0], [12.0, -15.0], [20.0, 15.0], [26.0, 0.0]]
#                    bank-angle command, piecewise constant like alpha_steps_deg
# e.g. +scenario.params.sine_period=2.5 or '+scenario.params.mu_steps_deg=[[4.0,10.0],[12.0,0.0]]'
params: {}
