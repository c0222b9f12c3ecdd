"""Control: command prefilter, dynamic-surface filters, the three-step backstepping controller."""
