# Structured errors the nominal model does not contain, so that the lumped uncertainty Delta(x) changes shape
# with the flight condition (forms, units and why each is plausible: STRUCTURED_ERRORS in
# hsuav_torch/vehicle/uncertainty.py; DESIGN notes in docs/results.md). Amplitudes are uniform half-ranges drawn
# per environment from the seed; control_loss is one-sided (a loss in [0, 0.15]).
# Chosen so that most sampled take-off vehicles still trim alpha 1-3.5 deg within +-19 deg of elevon (57, 48 and
# 53 of 64 for seeds 0-2): the feasibility screen (sim.feasibility) flags the others before a run.
# Scale (fits at Mach 15): Cm_alpha about the c.g. ~0.10/rad (take-off), one elevon 2.2e-4 Cm/deg.
ranges:
  x_cg: 0.1      # +-10 % c.g. position (0.29 m on the take-off vehicle): a shift whose moment grows with lift
  mass: 0.05
  inertia: 0.1
errors:
  dCm_alpha: 0.02     # 1/rad, about alpha_ref = 2.5 deg: +-20 % of the c.g. pitch stiffness
  dCm_alpha2: 0.3     # 1/rad^2: 2.8e-4 of Cm (1.3 deg of elevon) 1.75 deg from alpha_ref
  dCm_bump: 3.0e-4    # a bump at 3.0 deg, half-width 0.4 deg: 0.7 deg of elevon
  dCm_q: 0.1          # per unit q cbar / 2V (nominal Cm_q -0.22)
  dCl_beta: 0.01      # 1/rad (nominal -0.018)
  dCn_beta: 0.02      # 1/rad (nominal -0.062)
  dCn_r: 0.2          # per unit r b / 2V (nominal -0.42)
  control_loss: 0.15  # moment control power lost at high alpha: (1 - e s(alpha)), s rising about 3.0 deg
distribution: uniform
