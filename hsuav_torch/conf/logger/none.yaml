# Only metrics.json (for large sweeps).
tensorboard: false
figures: false
histograms: 50
