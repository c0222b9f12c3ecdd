"""Integration, closed-loop simulation, results and metrics."""
