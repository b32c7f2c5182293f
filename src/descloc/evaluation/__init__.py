"""Evaluation: per-query errors and percentile tables, the paper's published numbers, plots, the
localization figure and the interactive 3D view.
"""
