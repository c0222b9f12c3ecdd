# Concurrent learning (hsuav_torch/approximators/concurrent.py, ConcurrentRBF) in every step: the RBF (3^n grid,
# width 1, the RBF's gains) whose law also fits a per-environment stack of 10 recorded (S, Delta_hat) pairs
# (Chowdhary & Johnson, CDC 2010). Delta_hat = (z(k) - z(k-1))/dt + k_e z(k-1) + N + v, so error_gain k_e must be
# the step's controller gain: k1 = 0.5, k2 = 11, k3 = 13 (controller.k1, k2, k3; change it with them). Its keys,
# under params:
#   error_gain   float > 0, 1/s, the step's controller gain               set per loop below
#   stack_size   int >= 1, slots of the history stack                       default 10
#   novelty      float >= 0, recording threshold |S - S_last|^2 / |S|^2     default 0.1
# A bad value fails at start-up naming the key.
name: concurrent
loop1: {kind: concurrent, centres_per_dim: 3, width: 1.0, gamma_w: 1.0, sigma_w: 0.01, c0: 0.5,
        params: {error_gain: 0.5}}
loop2: {kind: concurrent, centres_per_dim: 3, width: 1.0, gamma_w: 4.0, sigma_w: 0.01, c0: 0.5,
        params: {error_gain: 11.0}}
loop3: {kind: concurrent, centres_per_dim: 3, width: 1.0, gamma_w: 10.0, sigma_w: 0.01, c0: 2.0,
        params: {error_gain: 13.0}}
