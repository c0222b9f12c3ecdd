# @package _global_
# Adaptation gains normalised by 1 + |S|^2.
approximator:
  loop1: {normalize: true}
  loop2: {normalize: true}
  loop3: {normalize: true}
