"""The embedded synthetic scene: geometry, procedural textures, a CPU ray caster, camera
trajectories. The entry point is :func:`descloc.synthetic.scene.generate_scene`.
"""
