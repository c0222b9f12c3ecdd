# The paper's multilayer NN in every step (eqs. 15-16, 22-24 as corrected in docs/controller.md#corrections-to-the-paper).
# Gains: the paper gives none; Gamma_w ~ 10, Gamma_v ~ 1 at a 2 ms step are the values docs/controller.md#adaptation-gains reports to work.
#
# Initial hidden weights V (hsuav_torch/approximators/mlp.py, MLP; docs/controller.md), per loop, under params:
#   init        hyperplanes (default) | uniform
#               hyperplanes: unit j's pre-activation a_j = init_gain d_j^T X + b_j, a random direction d_j and
#               biases b_j spread evenly over (-init_bias, init_bias), so that the units' regressors S - S'a differ
#               (0.13 ... 0.87 at the trim) and depend on X; uniform: V uniform in [-init_scale, init_scale] (every
#               unit's regressor then stays near 1/2 and the units learn the same)
#   init_gain   float > 0, 1/unit of the scaled input X       default 1.0 (4 and 2 let a vehicle of the paper
#               scenario depart: step 3's input delta_e closes a loop through N3; docs/controller.md)
#   init_bias   float >= 0, pre-activation at the trim X = 0  default 4.0 (units at a = -3.5, -2.5, ..., 3.5)
# e.g. '+approximator.loop3.params.init=uniform' or '+approximator.loop2.params.init_bias=3'. They are left out
# below, at their defaults, so that a loop can still switch kind (approximator.loop3.kind=rbf): a loop's params
# must be keywords of its class. A bad value fails at start-up naming the key.
name: mlp
loop1: {kind: mlp, hidden: 8, gamma_w: 1.0, gamma_v: 0.1, sigma_w: 0.01, sigma_v: 0.01, c0: 0.5}
loop2: {kind: mlp, hidden: 8, gamma_w: 10.0, gamma_v: 1.0, sigma_w: 0.01, sigma_v: 0.01, c0: 0.5}
loop3: {kind: mlp, hidden: 8, gamma_w: 10.0, gamma_v: 1.0, sigma_w: 0.01, sigma_v: 0.01, c0: 2.0}
