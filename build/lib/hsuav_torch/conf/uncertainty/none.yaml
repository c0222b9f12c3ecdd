ranges: {}
distribution: uniform
