"""Query localization: robust absolute pose (P3P + PROSAC/MLESAC), the two localizers and their
results files.
"""
