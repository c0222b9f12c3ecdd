# Gaussian RBF (fixed 3^n grid of centres over the scaled inputs, width 1) in every step.
# Gamma_w 3-5 for the 27-centre step-2 network and 10 in step 3 (docs/controller.md#adaptation-gains).
name: rbf
loop1: {kind: rbf, centres_per_dim: 3, width: 1.0, gamma_w: 1.0, sigma_w: 0.01, c0: 0.5}
loop2: {kind: rbf, centres_per_dim: 3, width: 1.0, gamma_w: 4.0, sigma_w: 0.01, c0: 0.5}
loop3: {kind: rbf, centres_per_dim: 3, width: 1.0, gamma_w: 10.0, sigma_w: 0.01, c0: 2.0}
