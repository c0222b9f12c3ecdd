# @package _global_
# Adaptation frozen in an environment while one of its surfaces saturates.
approximator:
  loop2: {freeze_on_saturation: true}
  loop3: {freeze_on_saturation: true}
