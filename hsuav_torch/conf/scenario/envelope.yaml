# Attitude mode across the envelope: ABSOLUTE alpha steps 1.5 -> 3.0 -> 2.25 deg and a +-0.75 deg sine (alpha spans
# 1.5-3.0 deg), a +-0.5 deg sideslip doublet at 1.5 deg, bank reversals +-10 deg at 2.25 deg (where the elevons
# have travel left for roll)
# (hsuav_torch/sim/scenarios.py, EnvelopeParams). Made for the take-off vehicle, which trims that range at Mach 15
# (the light one trims 2.6 deg at most): `experiment=envelope` selects the vehicle, the controller's alpha limits
# and the structured uncertainty with it. Timing and amplitudes are ours, not the paper's.
name: envelope
mach: 15.0
altitude: 33528.0
duration: 30.0
# scenario.params (schema: EnvelopeParams; an unknown name, a wrong type or a bad value fails at start-up naming
# scenario.params.<name>). Empty: every parameter at its default.
#   alpha_steps_deg  list of [t (s), alpha (deg)]   default [[2.0, 1.5], [7.0, 3.0], [12.0, 2.25]]  absolute alpha
#   alpha_sine_deg   float, deg                     default 0.75    sine amplitude, added from sine_start on
#   sine_period      float, s, > 0                  default 6.0
#   sine_start       float, s, >= 0                 default 22.0
#   mu_steps_deg     list of [t (s), mu (deg)]      default [[13, 10], [17, -10], [21, 0]]
#   beta_steps_deg   list of [t (s), beta (deg)]    default [[3, 0.5], [5, -0.5], [7, 0]]
params: {}
