"""The composition root: PyBullet world, cameras, controller, state machine, services and CLI.

It is the only package that knows the simulator and the only one that joins the others.
"""
