"""PyBullet co-simulation: world, multirotor bodies, wind fields, GNSS, links and the physics plant.

Implements :class:`chaoswarm.core.plant.Plant`; the CLI reaches it through the
``chaoswarm.plants`` entry point, so the grid-only path never imports pybullet.
"""
