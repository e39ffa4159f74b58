"""Metrics of a run against ground truth."""
