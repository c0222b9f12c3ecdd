# +-20 % on every aerodynamic coefficient group, +-10 % on mass and inertia, drawn per environment from the seed.
ranges:
  aero: 0.2
  mass: 0.1
  inertia: 0.1
distribution: uniform
