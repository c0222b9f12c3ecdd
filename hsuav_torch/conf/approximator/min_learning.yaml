# Minimal learning parameter (hsuav_torch/approximators/min_learning.py, MinLearning) in every step: one scalar
# theta per step estimating |W*|^2 over the RBF regressor (3^n grid, width 1), v = z (theta S^T S / (2 a^2) + c0/eta).
# gamma_w and sigma_w are theta's gain and leakage. Its own key, under params (left out: its default),
#   a   float > 0, Young's constant of the bound (the term's gain is 1/(2 a^2))   default 0.01 (1: theta does not
#       move at these errors; 0.001: the vehicles depart; MinLearning's docstring)
# e.g. '+approximator.loop3.params.a=0.02'. A bad value fails at start-up naming the key.
name: min_learning
loop1: {kind: min_learning, centres_per_dim: 3, width: 1.0, gamma_w: 1.0, sigma_w: 0.01, c0: 0.5}
loop2: {kind: min_learning, centres_per_dim: 3, width: 1.0, gamma_w: 4.0, sigma_w: 0.01, c0: 0.5}
loop3: {kind: min_learning, centres_per_dim: 3, width: 1.0, gamma_w: 10.0, sigma_w: 0.01, c0: 2.0}
