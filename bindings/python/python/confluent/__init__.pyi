"""Type stubs of confluent's Python API (the native module confluent._confluent)."""

import os
from typing import Any, Mapping, Optional, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

__version__: str

Scene = Union[None, str, os.PathLike[str], Mapping[str, Union[bool, int, float, str]]]
"""None (the defaults), a scene TOML path, TOML text, or a dict of dotted keys."""

Override = Union[bool, int, float, str]

def forces(
    x: ArrayLike,
    y: ArrayLike,
    p0: Union[ArrayLike, float],
    lx: float,
    ly: Optional[float] = None,
    *,
    ka: float = 1.0,
    kp: float = 1.0,
    a0: float = 1.0,
) -> dict[str, Any]:
    """Voronoi areas, perimeters and SPV forces of cells in a periodic box.

    The computation of `confluent forces`, to the last bit. Returns
    {"area", "perimeter", "fx", "fy": NDArray[float64] (N,), "energy": float}.
    Raises ValueError naming the problem.
    """

class Simulation:
    """A running simulation of a scene, stepped from Python.

    Stepped to its end, it holds the bits `confluent run` writes for the scene.
    p0, area, perimeter and theta are read-only views that change as it steps
    (read-only copies when run.resort_every renumbers the cells); positions is a
    copy. Every per-cell array is in the scene's numbering.
    """

    def __init__(self, scene: Scene = None, **overrides: Override) -> None: ...
    def step(self, n: int = 1) -> None:
        """Takes n steps without the GIL (RuntimeError if a step fails or the run is finished; KeyboardInterrupt on Ctrl-C, the steps taken kept)."""
    def add_force(self, fx: Union[ArrayLike, float], fy: Union[ArrayLike, float]) -> None:
        """Adds a host force to the computed forces of the next step only."""
    def set_p0(self, p0: Union[ArrayLike, float]) -> None:
        """Sets every cell's shape index (not in substrate scenes)."""
    @property
    def positions(self) -> NDArray[np.float64]:
        """(N, 2) positions in the box (a copy)."""
    @property
    def p0(self) -> NDArray[np.float64]:
        """Shape indices (read-only view)."""
    @property
    def area(self) -> Optional[NDArray[np.float64]]:
        """Voronoi areas (read-only view; None without mechanics)."""
    @property
    def perimeter(self) -> Optional[NDArray[np.float64]]:
        """Voronoi perimeters (read-only view; None without mechanics)."""
    @property
    def theta(self) -> NDArray[np.float64]:
        """Polarity angles (read-only view)."""
    @property
    def t(self) -> float:
        """Time since the start of production (negative during relaxation)."""
    @property
    def steps(self) -> int:
        """Steps taken, relaxation included."""
    @property
    def total_steps(self) -> int:
        """run.relax_steps + run.steps."""
    @property
    def done(self) -> bool:
        """Whether the run has taken all its steps."""
    @property
    def cells(self) -> int:
        """Number of cells."""
    @property
    def box_side(self) -> float:
        """Side of the square periodic box."""
    @property
    def scene(self) -> str:
        """The resolved scene as TOML."""
    def observe(self) -> dict[str, Any]:
        """The rigidity observers' record so far (observe.rigidity = true)."""
    def checkpoint(self, path: Union[None, str, os.PathLike[str]] = None) -> str:
        """The full state as checkpoint.json text (also written to path if given)."""
    @staticmethod
    def restore(checkpoint: Union[str, os.PathLike[str]]) -> "Simulation":
        """A simulation from checkpoint text, a checkpoint.json path or a run folder."""
    def summary(self) -> dict[str, Any]:
        """What summary.json holds, for the steps so far."""

def run(
    scene: Scene = None,
    out: Union[str, os.PathLike[str]] = "confluent-run",
    *,
    resume: bool = False,
    force: bool = False,
    progress: bool = False,
    **overrides: Override,
) -> dict[str, Any]:
    """Does what `confluent run` does; returns the summary dict (KeyboardInterrupt on Ctrl-C, its checkpoint written: resume=True continues)."""
