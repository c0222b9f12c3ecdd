tensorboard: true
figures: true
trajectory: true
histograms: 50
