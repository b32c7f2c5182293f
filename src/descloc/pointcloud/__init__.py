"""Point clouds: reading scanner and MVS clouds (PLY, PCD, LAS/LAZ, E57), writing PLY,
filtering, the map.
"""
