# @package _global_
# Explicit Euler instead of RK4 for the plant (integrator ablation).
sim:
  integrator: euler
