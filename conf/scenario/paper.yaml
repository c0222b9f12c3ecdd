# Flight-path mode, the paper's Figs. 1-7: gamma (the paper's theta) ramp 0 -> 1 deg, heading held, beta = 0.
name: paper
mach: 15.0
altitude: 33528.0
duration: 30.0
params: {}
