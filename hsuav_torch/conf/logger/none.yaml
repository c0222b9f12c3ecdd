# Only metrics.json (for large sweeps).
tensorboard: false
figures: false
trajectory: false
histograms: 50
flush_s: 5.0
weight_elements: true  # a trace per adapted weight (the W3 charts); false: histograms and norms only
