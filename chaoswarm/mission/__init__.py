"""Scenario files, the per-trial draw, the mission loop and its results."""
