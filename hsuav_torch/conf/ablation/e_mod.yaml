# @package _global_
# e-modification (leakage sigma |z|) instead of sigma-modification.
approximator:
  loop1: {modification: e}
  loop2: {modification: e}
  loop3: {modification: e}
