"""Evaluation: per-query errors and percentile tables, the paper's published numbers, plots and
the localization figure.
"""
