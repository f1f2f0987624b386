"""A time series of VTU files with a ParaView ``.pvd`` collection."""

from __future__ import annotations

import os
from pathlib import Path

import meshio
import numpy as np


class VtuSeries:
    """Writes ``<name>/step_NNNNN.vtu`` files and keeps ``<name>.pvd`` listing them.

    Parameters
    ----------
    directory : output directory.
    name : series name (the folder and the .pvd file).
    points, hexes : the reference mesh (m; VTK hexahedron ordering).
    cell_data : constant cell fields (e.g. region ids) written into every file.
    """

    def __init__(
        self,
        directory: Path,
        name: str,
        points: np.ndarray,
        hexes: np.ndarray,
        cell_data: dict[str, np.ndarray] | None = None,
    ):
        self.directory = Path(directory)
        self.name = name
        self.folder = self.directory / name
        self.folder.mkdir(parents=True, exist_ok=True)
        self.points = points
        self.cells = [("hexahedron", np.asarray(hexes))]
        self.cell_data = {k: [np.asarray(v)] for k, v in (cell_data or {}).items()}
        self.entries: dict[int, tuple[float, str]] = {}

    @property
    def pvd(self) -> Path:
        return self.directory / f"{self.name}.pvd"

    def write(self, step: int, t: float, point_data: dict[str, np.ndarray]) -> Path:
        """Write one step (reference coordinates; warp by ``displacement`` in ParaView)."""
        rel = f"{self.name}/step_{step:05d}.vtu"
        mesh = meshio.Mesh(self.points, self.cells, point_data=point_data, cell_data=self.cell_data)
        mesh.write(self.directory / rel)
        self.entries[step] = (t, rel)
        self._write_pvd()
        return self.directory / rel

    def adopt(self, step: int, t: float) -> None:
        """List a file an earlier (interrupted) run wrote, if it is there."""
        rel = f"{self.name}/step_{step:05d}.vtu"
        if (self.directory / rel).exists():
            self.entries[step] = (t, rel)
            self._write_pvd()

    def _write_pvd(self) -> None:
        rows = "\n".join(
            f'    <DataSet timestep="{t:.9g}" file="{f}"/>' for _, (t, f) in sorted(self.entries.items())
        )
        text = (
            '<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n'
            f"  <Collection>\n{rows}\n  </Collection>\n</VTKFile>\n"
        )
        tmp = self.pvd.with_suffix(".tmp")
        tmp.write_text(text)
        os.replace(tmp, self.pvd)
