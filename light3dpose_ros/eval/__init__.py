"""Evaluation: the accuracy benchmark per number of views, the tracking benchmark, metrics, plots."""
