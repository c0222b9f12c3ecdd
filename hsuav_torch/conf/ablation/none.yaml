# @package _global_
# No ablation: the configuration as composed.
