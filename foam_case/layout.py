"""Names fixed by the case layout: directories, files, patches, function objects.

One place per name: every module that needs a path or a patch name imports it from here.
"""

from __future__ import annotations

from pathlib import Path

#: Patch names of the quarter cavity (input interface of :class:`foam_case.mesh.HexMesh`).
WALL_PATCH = "wall"
SYMMETRY_PATCHES = ("symmetry_x", "symmetry_y", "symmetry_z")
EXIT_PATCH = "exit"
#: The symmetry plane at the tube centre (z = 0), where the centre pressure is taken.
CENTRE_PATCH = "symmetry_z"

POLYMESH_DIR = Path("constant") / "polyMesh"
SYSTEM_DIR = Path("system")
CONTROL_DICT = SYSTEM_DIR / "controlDict"
LOG_DIR = Path("logs")
PARAVIEW_FILE = "case.foam"
INITIAL_TIME = "0"

#: Function object names; they name the postProcessing subdirectories.
SURFACES_FO = "wallSurfaces"
SHEAR_FO = "wallShearStress"
#: Fields the runner reads from a time directory.
PRESSURE = "p"
VELOCITY = "U"
FLUX = "phi"
SHEAR = "wallShearStress"
POINT_DISPLACEMENT = "pointDisplacement"
#: Fields a quasi-steady run starts from (the iterate), and where the accepted ones wait.
START_FIELDS = ("U", "Uf", "p")
ACCEPTED_DIR = Path("accepted")

SOLVER = "pimpleFoam"
#: Environment OpenFOAM v1912 (Debian) needs; sourcing etc/bashrc is broken.
FOAM_ENV = {"WM_PROJECT_DIR": "/usr/share/openfoam"}
