# @package _global_
# No leakage in the adaptive laws (pure gradient laws: weights may drift).
approximator:
  loop1: {modification: none}
  loop2: {modification: none}
  loop3: {modification: none}
