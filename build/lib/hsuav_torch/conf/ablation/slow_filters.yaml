# @package _global_
# Dynamic-surface filters five times slower than the default 0.02 s.
controller:
  tau2: 0.1
  tau3: 0.1
