"""Infrastructure shared by every stage: atomic file output, job logging, rotations and
projections.
"""
