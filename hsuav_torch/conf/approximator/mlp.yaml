# The paper's multilayer NN in every step (eqs. 15-16, 22-24 as corrected in DESIGN.md s. 4).
# Gains: the paper gives none; Gamma_w ~ 10, Gamma_v ~ 1 at a 2 ms step are the values DESIGN.md reports to work.
name: mlp
loop1: {kind: mlp, hidden: 8, gamma_w: 1.0, gamma_v: 0.1, sigma_w: 0.01, sigma_v: 0.01, c0: 0.5}
loop2: {kind: mlp, hidden: 8, gamma_w: 10.0, gamma_v: 1.0, sigma_w: 0.01, sigma_v: 0.01, c0: 0.5}
loop3: {kind: mlp, hidden: 8, gamma_w: 10.0, gamma_v: 1.0, sigma_w: 0.01, sigma_v: 0.01, c0: 2.0}
