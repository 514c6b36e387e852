"""Simulation: the PyBullet world that stands in for the arena, and the robots' own dynamics.

:mod:`swarm.sim.dynamics` holds the robots' velocity loop as a pure function,
:mod:`swarm.sim.spawn` the seeded start positions and :mod:`swarm.sim.world` the physics world.
Importing this package starts nothing.
"""
