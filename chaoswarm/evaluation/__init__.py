"""Experiments, statistics, the GA, grid-vs-physics comparisons and sweeps."""
