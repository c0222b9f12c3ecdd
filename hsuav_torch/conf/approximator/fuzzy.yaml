# Fuzzy logic system (hsuav_torch/approximators/fuzzy.py, Fuzzy) in every step: 3 Gaussian sets per input (width 1)
# over [-1, 1], one rule per combination, product inference, normalised fuzzy basis functions, singleton
# consequents tuned by the RBF's sigma-modified law. The normalised basis is small (|xi|^2 = 0.075 at the trim
# for 27 rules, 0.032 for step 1's 81, against the RBF's |S|^2 = 2.05 and 2.61), so the gains are the RBF's times
# the ratio (27 in steps 2-3, 82 in step 1; rounded), so that Gamma_w |xi|^2, the adaptation rate, is the RBF's.
name: fuzzy
loop1: {kind: fuzzy, centres_per_dim: 3, width: 1.0, gamma_w: 80.0, sigma_w: 0.01, c0: 0.5}
loop2: {kind: fuzzy, centres_per_dim: 3, width: 1.0, gamma_w: 110.0, sigma_w: 0.01, c0: 0.5}
loop3: {kind: fuzzy, centres_per_dim: 3, width: 1.0, gamma_w: 270.0, sigma_w: 0.01, c0: 2.0}
