# Fully tuned RBF (centres and widths adapted too, the paper's conclusion) in every step.
name: rbf_full
loop1: {kind: rbf_full, centres_per_dim: 3, width: 1.0, gamma_w: 1.0, gamma_c: 0.1, gamma_s: 0.05, c0: 0.5}
loop2: {kind: rbf_full, centres_per_dim: 3, width: 1.0, gamma_w: 4.0, gamma_c: 0.5, gamma_s: 0.1, c0: 0.5}
loop3: {kind: rbf_full, centres_per_dim: 3, width: 1.0, gamma_w: 10.0, gamma_c: 0.5, gamma_s: 0.1, c0: 2.0}
