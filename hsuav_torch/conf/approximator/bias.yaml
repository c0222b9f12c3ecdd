# Adaptive bias (constant regressor S = 1, the same sigma-modified law and robust term) in every step: the
# baseline a function approximator must beat. Gains as the RBF's.
name: bias
loop1: {kind: bias, gamma_w: 1.0, sigma_w: 0.01, c0: 0.5}
loop2: {kind: bias, gamma_w: 4.0, sigma_w: 0.01, c0: 0.5}
loop3: {kind: bias, gamma_w: 10.0, sigma_w: 0.01, c0: 2.0}
