# @package _global_
# The envelope study: the take-off vehicle (which trims alpha 1-3.5 deg at Mach 15; the scenario flies 1.5-3.0) flying the envelope scenario
# under the structured uncertainty, with the controller's alpha limits widened to the scenario's range.
#   hsuav-run +experiment=envelope approximator=rbf sim.batch_size=32
defaults:
  - override /vehicle: takeoff
  - override /scenario: envelope
  - override /uncertainty: structured

controller:
  alpha_min_deg: 0.5
  alpha_max_deg: 3.5
