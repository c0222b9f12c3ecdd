# Only metrics.json (for large sweeps).
tensorboard: false
figures: false
trajectory: false
histograms: 50
flush_s: 5.0
