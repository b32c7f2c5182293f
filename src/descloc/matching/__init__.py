"""2D-3D matching: ζ training pairs, the Random Forest Descriptor-Matcher, its shortlist and
compiled forest.
"""
