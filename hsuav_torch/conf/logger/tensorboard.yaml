tensorboard: true
figures: true
trajectory: true
histograms: 50
flush_s: 5.0   # s of wall time between writes of the events while a run goes (live TensorBoard)
