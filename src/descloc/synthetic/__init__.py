"""The embedded synthetic scene: geometry, procedural textures, a CPU ray caster, camera
trajectories.
"""
