"""confluent: the Self-Propelled Voronoi tissue simulator, from Python.

- ``forces(x, y, p0, lx)``: Voronoi areas, perimeters and SPV forces of a
  configuration (what ``confluent forces`` computes, to the last bit).
- ``Simulation(scene, **overrides)``: a tissue stepped from Python, with host
  forces and shape indices in between steps.
- ``run(scene, out, **overrides)``: what ``confluent run`` does; returns the summary.

Scenes are TOML files, TOML text or dicts of dotted keys (``{"tissue.cells": 256}``);
overrides take the dotted names ``confluent run --set`` takes, as
``**{"run.steps": 1000}``.
"""

from ._confluent import Simulation, __version__, forces, run

__all__ = ["Simulation", "forces", "run", "__version__"]
