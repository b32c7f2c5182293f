"""Structure from motion with pycolmap: incremental reconstruction, the SIFT extractor,
alignment to the ground-truth frame.
"""
