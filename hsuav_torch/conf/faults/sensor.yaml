# Measurement noise (white, per controller sample) and an angle-of-attack bias.
sensor_noise: {alpha: 0.01, beta: 0.01, mu: 0.01, p: 0.05, q: 0.05, r: 0.05}
sensor_bias: {alpha: 0.02}
