tensorboard: true
figures: true
trajectory: true
histograms: 50
flush_s: 5.0   # s of wall time between writes of the events while a run goes (live TensorBoard)
weight_elements: true  # a trace per adapted weight (the W3 charts); false: histograms and norms only
figure_processes: 0  # processes drawing the figures (forked, Linux only): 0, one per CPU the run may use; 1: in the run
