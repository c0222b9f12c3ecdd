# @package _global_
# Adaptation off in every step: each approximator is evaluated at its initial weights (robust terms on), so that
# an architecture's gain over it is what its adaptive law learns.
approximator:
  loop1: {adapt: false}
  loop2: {adapt: false}
  loop3: {adapt: false}
