tensorboard: true
figures: true
histograms: 50
