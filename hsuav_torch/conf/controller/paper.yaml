# The paper's section 4 gains, l1 = 11, l2 = 13 read as k2 = 11, k3 = 13 (docs/controller.md#gains);
# k1, tau2, tau3, the speed loop and the prefilter are the values docs/controller.md#gains reports to fly the default vehicle.
dt: 0.002
k1: 0.5
k2: 11.0
k3: 13.0
tau2: 0.02
tau3: 0.02
tau_delta: 2.0
k_v: 0.5
k_vi: 0.05
prefilter_omega: 2.0
prefilter_zeta: 1.0
alpha_min_deg: -1.0
alpha_max_deg: 2.5
mu_max_deg: 30.0
newton_iterations: 3
