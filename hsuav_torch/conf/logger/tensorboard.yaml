tensorboard: true
figures: true
trajectory: true
histograms: 50
flush_s: 5.0   # s of wall time between writes of the events while a run goes (live TensorBoard)
weight_elements: true  # a trace per adapted weight (the W3 charts); false: histograms and norms only
figure_processes: 0  # processes drawing the figures (forked, Linux only): 0, one per CPU the run may use; 1: in the run
figure_format: png  # png, pdf, svg or eps (pdf, svg, eps: vector)
figure_dpi: null  # dots per inch; null: the style's savefig.dpi, else 110
figure_titles: true  # false: no run-description titles (for a paper, whose caption says it)
figure_style: ""  # a matplotlib style name (e.g. seaborn-v0_8-paper) or the path of an .mplstyle / rcParams file
