# @package _global_
# Robust terms r1, r2, v3 switched off in every step.
approximator:
  loop1: {robust: false}
  loop2: {robust: false}
  loop3: {robust: false}
