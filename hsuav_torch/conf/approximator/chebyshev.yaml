# Chebyshev polynomial functional-link network (hsuav_torch/approximators/chebyshev.py, Chebyshev) in every step:
# the products of the clipped scaled inputs' Chebyshev polynomials of total degree <= 3 (20 terms for 3 inputs),
# linear in W, the RBF's sigma-modified law and robust term. Gains as the RBF's. Its own key, under params
# (left out: its default),
#   degree   int >= 0, highest total degree of the tensor basis   default 3
# e.g. '+approximator.loop3.params.degree=2'. A bad value fails at start-up naming the key.
name: chebyshev
loop1: {kind: chebyshev, gamma_w: 1.0, sigma_w: 0.01, c0: 0.5}
loop2: {kind: chebyshev, gamma_w: 4.0, sigma_w: 0.01, c0: 0.5}
loop3: {kind: chebyshev, gamma_w: 10.0, sigma_w: 0.01, c0: 2.0}
