# Flight-path mode: level heading change 0 -> 1 deg over 30 s (about 15 deg of bank at Mach 15).
name: turn
mach: 15.0
altitude: 33528.0
duration: 40.0
params: {}
