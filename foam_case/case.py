"""Write a complete pimpleFoam case for the quarter cavity from a :class:`HexMesh`.

Each patch has a *role*; the role decides its polyMesh type and the boundary condition of
every field, so verification cases (a fixed-pressure inlet, a rigid wall) are the same
writer with other roles.
"""

from __future__ import annotations

import logging
import math
import shutil
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, Literal

import numpy as np

from . import layout
from .foamfile import Dimensions, FoamHeader, Format, Uniform, read_foam, write_foam
from .mesh import HexMesh, PolyMesh, patch_point_order, write_polymesh
from .units import FluidProperties

__all__ = [
    "PRESSURE_SOLVERS",
    "ROLES",
    "CaseConfig",
    "FoamCase",
    "open_case",
    "write_case",
    "write_case_dicts",
    "write_control_dict",
    "write_field",
]

log = logging.getLogger(__name__)

Role = Literal["moving_wall", "rigid_wall", "symmetry", "outlet", "inlet"]
#: polyMesh patch type of each role.
ROLES: Mapping[str, str] = MappingProxyType(
    {
        "moving_wall": "wall",
        "rigid_wall": "wall",
        "symmetry": "symmetryPlane",
        "outlet": "patch",
        "inlet": "patch",
    }
)
DEFAULT_ROLES: Mapping[str, str] = MappingProxyType(
    {
        layout.WALL_PATCH: "moving_wall",
        **{s: "symmetry" for s in layout.SYMMETRY_PATCHES},
        layout.EXIT_PATCH: "outlet",
    }
)

#: Pressure solver presets (see bench/fluid.py for their cost on the long thin mesh).
PRESSURE_SOLVERS: Mapping[str, Mapping[str, Any]] = MappingProxyType(
    {
        "GAMG": {"solver": "GAMG", "smoother": "GaussSeidel"},
        "GAMG-algebraicPair": {
            "solver": "GAMG",
            "smoother": "GaussSeidel",
            "agglomerator": "algebraicPair",
            "nCellsInCoarsestLevel": 10,
        },
        "GAMG-algebraicPair-DIC": {
            "solver": "GAMG",
            "smoother": "DICGaussSeidel",
            "agglomerator": "algebraicPair",
            "nCellsInCoarsestLevel": 10,
        },
        # pairs the cells across the gap first: 11 iterations per solve with 8 cells
        # across, but 108 / 286 / 1363 with 6 / 7 / 14 (bench/fluid.py, study accuracy)
        "GAMG-faceAreaPair-DIC": {
            "solver": "GAMG",
            "smoother": "DIC",
            "agglomerator": "faceAreaPair",
            "nCellsInCoarsestLevel": 10,
        },
        "PCG-DIC": {"solver": "PCG", "preconditioner": "DIC"},
        "PCG-GAMG": {
            "solver": "PCG",
            "preconditioner": {
                "preconditioner": "GAMG",
                "smoother": "DICGaussSeidel",
                "agglomerator": "algebraicPair",
            },
        },
    }
)


@dataclass(frozen=True)
class CaseConfig:
    """Settings of one fluid case (SI units).

    Parameters
    ----------
    fluid : FluidProperties
        Density (kg/m^3) and dynamic viscosity (Pa s).
    dt : float
        Initial time step (s), > 0; the runner may pass another per step.
    write_format : {"binary", "ascii"}
        OpenFOAM writeFormat (binary starts 2-3x faster).
    pressure_solver : str
        Key of :data:`PRESSURE_SOLVERS`.
    patch_roles : mapping of patch name to role
        Roles: ``moving_wall``, ``rigid_wall``, ``symmetry``, ``outlet``, ``inlet``.
    inlet_pressure, outlet_pressure : float
        Pressure (Pa) on ``inlet`` / ``outlet`` patches.
    ddt_scheme : {"Euler", "backward"}
        Time scheme.
    n_outer_correctors, n_correctors : int
        Most PIMPLE outer loops, and pressure correctors, per step (>= 1). This flow is
        viscous-dominated (dt ~ 40-200 viscous times a^2/nu) on cells of aspect ratio
        ~100: PISO correctors barely converge it, SIMPLEC outer loops do, each one
        shrinking the pressure error by a factor of about 0.8 (bench/fluid.py, study
        ``accuracy``). With ``outer_tolerance`` the loops stop earlier; this is the cap.
    consistent : bool
        SIMPLEC pressure correction (needed by the outer loops without p relaxation).
    momentum_predictor : bool
        Solve the momentum predictor.
    relax_u, relax_p : float
        Under-relaxation of U (equation) and p (field) in all but the final outer loop.
        In a squeeze flow with 4-8 cells across the half gap U at 1 converges a little
        faster (its unrelaxed final loop then matches the others), but with 14 across
        (the medium cavity) it diverges; 0.9 converges there in under 100 loops.
    outer_tolerance : float
        If > 0, stop the outer loops once p's normalised initial residual is below it
        (>= 0; 0: run all ``n_outer_correctors``). Right where the wall motion drives the
        flow, so that an error in U shows in p. Measured (bench/fluid.py, study
        ``accuracy``): at 1e-5 a squeeze step's centre pressure is within 3e-5
        (2.3k-cell cavity) and 2e-4 (9.6k-cell box) of the step converged by 300-600
        loops, its exit flow within 2e-5, in 30-40 loops. Wrong for a flow the pressure drives:
        the Poiseuille duct's p residual is below 1e-7 after 2 loops with its flow rate
        still 1.2 % low.
    pressure_rel_tol : float
        Relative tolerance of every pressure solve, in [0, 1): v1912's pimpleFoam solves
        each outer loop's pressure with the ``pFinal`` settings, and the outer loops
        converge it anyway: 0.05 halves the pressure iterations and leaves the exit flow
        within 1e-6 of the tight solve's. Loose solves on a mesh that OpenFOAM's own
        motion has inverted end in a floating-point exception, not in the volume check
        after the run: use it with ``mesh_motion = "harmonic"``, whose meshes are checked
        before OpenFOAM runs (the orchestrator's setting).
    inertia : bool
        Keep the fluid's du/dt (OpenFOAM's ddt term; the default). Without it (a
        quasi-steady flow, for a small Womersley number a sqrt(omega / nu)) each rerun of a
        step starts from the previous run's U, Uf and p and takes them as its old time too,
        so the ddt term is a pseudo-time term that vanishes as the reruns (Picard
        iterations) converge: the outer loops go on where the last run stopped. Measured
        on the coarse cavity's step (2.3k cells): 11 loops instead of 43 from a converged
        neighbour, the velocity within 1.4e-5 of its peak of the fully converged step, where
        43 loops from t_n leave 2.5e-3 (the pressure is within 3e-5 either way).
    tolerance : float
        Absolute tolerance of the final pressure and velocity solves (> 0).
    max_iterations : int
        Linear solver iteration cap (>= 1).
    stall_residual : float
        A solve that reaches ``max_iterations`` fails the step only if its final
        normalised residual is above this (> 0). Below it the solve has reached the
        round-off floor of these anisotropic meshes (seen: PCG stalling at 2.5e-6 on
        pressures ~1e4 m^2/s^2) and the step is kept, with a warning.
    paraview_interval : int
        Keep every n-th accepted time directory for ParaView (0: keep none but the last).
    mesh_motion : {"laplacian", "harmonic"}
        How the mesh follows a moving wall. ``laplacian``: OpenFOAM's
        ``displacementLaplacian`` (quadratic inverse-distance diffusivity) spreads the
        wall displacement. Stiff next to the wall and soft in the middle, it crushes the
        cells in the middle of a closing gap, and its cell-centred solution reaches the
        points by interpolation, which lags the wall where the motion varies steeply.
        Measured on the draft cavity: cells fold from 0.5 closure (fraction of the half
        gap) when the wall jumps there from rest, at 0.84-0.87 when it closes in 10-30
        steps; with ``uniform`` diffusivity a gap closing evenly reaches 0.97, but a wall
        bulged to 86 % at the exit (80 % one layer in) folds cells next to it.
        ``harmonic``: the caller gives every point's displacement (the runner's
        ``mesh_motion`` callable; the orchestrator's is the trilinear finite-element
        harmonic extension of the wall displacement over the undeformed mesh, with
        symmetry-plane and outlet points keeping their normal component zero, exact for a
        wall moving linearly in space), and the runner hands it to OpenFOAM as the
        motion solver's reference points (``<t_n>/polyMesh/points0``) with zero
        ``pointDisplacement``: the mesh lands exactly on those points. The same bulged
        wall at 86 % then keeps 0.11 of its smallest corner Jacobian (1 - 0.86 = 0.14
        at best).
    """

    fluid: FluidProperties
    dt: float = 1e-4
    write_format: Format = "binary"
    pressure_solver: str = "PCG-DIC"
    patch_roles: Mapping[str, str] = field(default_factory=lambda: dict(DEFAULT_ROLES))
    inlet_pressure: float = 0.0
    outlet_pressure: float = 0.0
    ddt_scheme: Literal["Euler", "backward"] = "Euler"
    n_outer_correctors: int = 50
    n_correctors: int = 1
    consistent: bool = True
    momentum_predictor: bool = True
    relax_u: float = 0.9
    relax_p: float = 1.0
    outer_tolerance: float = 0.0
    pressure_rel_tol: float = 0.0
    tolerance: float = 1e-9
    max_iterations: int = 1000
    stall_residual: float = 1e-5
    paraview_interval: int = 0
    mesh_motion: Literal["laplacian", "harmonic"] = "laplacian"
    inertia: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.fluid, FluidProperties):
            raise TypeError(f"CaseConfig.fluid: need FluidProperties, got {type(self.fluid).__name__}")
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"CaseConfig.dt must be finite and > 0 s, got {self.dt}")
        if self.write_format not in ("binary", "ascii"):
            raise ValueError(f"CaseConfig.write_format: 'binary' or 'ascii', got {self.write_format!r}")
        if self.pressure_solver not in PRESSURE_SOLVERS:
            raise ValueError(
                f"CaseConfig.pressure_solver: one of {sorted(PRESSURE_SOLVERS)}, got {self.pressure_solver!r}"
            )
        bad = {k: v for k, v in self.patch_roles.items() if v not in ROLES}
        if bad:
            raise ValueError(f"CaseConfig.patch_roles: roles must be in {sorted(ROLES)}, got {bad}")
        if self.ddt_scheme not in ("Euler", "backward"):
            raise ValueError(f"CaseConfig.ddt_scheme: 'Euler' or 'backward', got {self.ddt_scheme!r}")
        for name in ("n_outer_correctors", "n_correctors", "max_iterations"):
            if int(getattr(self, name)) != getattr(self, name) or getattr(self, name) < 1:
                raise ValueError(f"CaseConfig.{name} must be an integer >= 1, got {getattr(self, name)}")
        for name in ("relax_u", "relax_p"):
            if not (0 < getattr(self, name) <= 1):
                raise ValueError(f"CaseConfig.{name} must be in (0, 1], got {getattr(self, name)}")
        if not (self.outer_tolerance >= 0):
            raise ValueError(f"CaseConfig.outer_tolerance must be >= 0, got {self.outer_tolerance}")
        if not (0 <= self.pressure_rel_tol < 1):
            raise ValueError(f"CaseConfig.pressure_rel_tol must be in [0, 1), got {self.pressure_rel_tol}")
        for name in ("tolerance", "stall_residual"):
            if not (getattr(self, name) > 0):
                raise ValueError(f"CaseConfig.{name} must be > 0, got {getattr(self, name)}")
        if int(self.paraview_interval) != self.paraview_interval or self.paraview_interval < 0:
            raise ValueError(
                f"CaseConfig.paraview_interval must be an integer >= 0, got {self.paraview_interval}"
            )
        if not isinstance(self.inertia, bool):
            raise ValueError(f"CaseConfig.inertia must be True or False, got {self.inertia!r}")
        if self.mesh_motion not in ("laplacian", "harmonic"):
            raise ValueError(f"CaseConfig.mesh_motion: 'laplacian' or 'harmonic', got {self.mesh_motion!r}")
        object.__setattr__(self, "patch_roles", MappingProxyType(dict(self.patch_roles)))  # immutable copy

    @property
    def moving(self) -> bool:
        """Whether the mesh moves (some patch is a ``moving_wall``)."""
        return "moving_wall" in self.patch_roles.values()

    def patches_with(self, role: str) -> list[str]:
        return [name for name, r in self.patch_roles.items() if r == role]


@dataclass(frozen=True, eq=False)
class FoamCase:
    """A written case: its directory, meshes, config and the wall point numbering.

    Attributes
    ----------
    wall_point_ids : (P,) int
        Sorted unique input point ids of the moving wall(s); wall displacements and point
        tractions are given/returned in this order.
    wall_to_foam : (P,) int
        ``values[wall_to_foam]`` puts values given per ``wall_point_ids`` into the
        OpenFOAM patch point order.
    """

    case_dir: Path
    mesh: HexMesh
    polymesh: PolyMesh
    config: CaseConfig
    wall_patch: str
    wall_point_ids: np.ndarray
    wall_to_foam: np.ndarray

    @property
    def wall_faces(self) -> np.ndarray:
        """(F, 4) wall quads oriented out of the fluid, in OpenFOAM (= input) order."""
        return self.polymesh.patch_faces(self.wall_patch)


# --------------------------------------------------------------------------- dictionaries

_ZERO_VECTOR = Uniform((0.0, 0.0, 0.0))


def _field_bcs(config: CaseConfig) -> dict[str, dict[str, dict]]:
    """Boundary conditions of U, p, pointDisplacement for each patch, from its role."""
    table: dict[str, dict[str, dict]] = {
        layout.VELOCITY: {},
        layout.PRESSURE: {},
        layout.POINT_DISPLACEMENT: {},
    }
    for name, role in config.patch_roles.items():
        if role in ("moving_wall", "rigid_wall"):
            u = (
                {"type": "movingWallVelocity", "value": _ZERO_VECTOR}
                if role == "moving_wall"
                else {"type": "noSlip"}
            )
            p = {"type": "fixedFluxPressure", "value": Uniform(0.0)}
            d = {"type": "fixedValue", "value": _ZERO_VECTOR}
        elif role == "symmetry":
            u = p = d = {"type": "symmetryPlane"}
        else:  # outlet / inlet: fixed pressure, free velocity, mesh slides in plane
            p_pa = config.inlet_pressure if role == "inlet" else config.outlet_pressure
            u = {"type": "zeroGradient"}
            p = {"type": "fixedValue", "value": Uniform(float(config.fluid.kinematic_pressure(p_pa)))}
            d = {"type": "slip"}
        table[layout.VELOCITY][name], table[layout.PRESSURE][name], table[layout.POINT_DISPLACEMENT][name] = (
            u,
            p,
            d,
        )
    return table


def _fv_schemes(config: CaseConfig) -> dict:
    return {
        "ddtSchemes": {"default": config.ddt_scheme},
        "gradSchemes": {"default": ("Gauss", "linear")},
        "divSchemes": {
            "default": "none",
            "div(phi,U)": ("Gauss", "linear"),
            "div((nuEff*dev2(T(grad(U)))))": ("Gauss", "linear"),
        },
        "laplacianSchemes": {"default": ("Gauss", "linear", "corrected")},
        "interpolationSchemes": {"default": "linear"},
        "snGradSchemes": {"default": "corrected"},
        "wallDist": {"method": "meshWave"},
    }


def _fv_solution(config: CaseConfig) -> dict:
    base = dict(PRESSURE_SOLVERS[config.pressure_solver])
    cap = {"maxIter": config.max_iterations}
    p = {**base, "tolerance": config.tolerance, "relTol": config.pressure_rel_tol, **cap}
    # U to full tolerance in every outer loop: a loose U solve lets the loop drift
    u_solver = {
        "solver": "PBiCGStab",
        "preconditioner": "DILU",
        "tolerance": config.tolerance,
        "relTol": 0.0,
        **cap,
    }
    pcorr = {**p, "relTol": 0.0}  # the mesh-flux correction sets the step's volume balance
    solvers = {"p": p, "pFinal": {**p}, '"pcorr.*"': pcorr, '"U.*"': u_solver}
    if config.moving:
        # PCG: GAMG stalls on some of these anisotropic meshes (see PRESSURE_SOLVERS)
        disp = {"solver": "PCG", "preconditioner": "DIC", "tolerance": 1e-10, "relTol": 0.0, **cap}
        solvers['"cellDisplacement.*"'] = disp
    pimple: dict[str, Any] = {
        "momentumPredictor": config.momentum_predictor,
        "nOuterCorrectors": config.n_outer_correctors,
        "nCorrectors": config.n_correctors,
        "nNonOrthogonalCorrectors": 0,
        "consistent": config.consistent,
    }
    if config.outer_tolerance > 0:
        # p only: the normalised residual of a null U component (Ux in duct flow) stays O(1e-3)
        pimple["residualControl"] = {layout.PRESSURE: {"tolerance": config.outer_tolerance, "relTol": 0}}
    if config.moving:
        pimple.update(correctPhi=True, moveMeshOuterCorrectors=False, checkMeshCourantNo=False)
    relax = {
        "equations": {"U": config.relax_u, "UFinal": 1.0},
        "fields": {"p": config.relax_p, "pFinal": 1.0},
    }
    return {"solvers": solvers, "PIMPLE": pimple, "relaxationFactors": relax}


def _function_objects(config: CaseConfig) -> dict:
    walls = config.patches_with("moving_wall") + config.patches_with("rigid_wall")
    common = {"writeControl": "writeTime", "executeControl": "timeStep"}
    return {
        layout.SHEAR_FO: {
            "type": "wallShearStress",
            "libs": ['"libfieldFunctionObjects.so"'],
            "patches": walls,
            "log": False,
            **common,
        },
        layout.SURFACES_FO: {
            "type": "surfaces",
            "libs": ['"libsampling.so"'],
            "surfaceFormat": "raw",
            "interpolate": False,
            "fields": [layout.PRESSURE, layout.SHEAR],
            "surfaces": [
                w
                for name in walls
                for w in (
                    name,
                    {"type": "patch", "patches": [name], "interpolate": False, "triangulate": False},
                )
            ],
            **common,
        },
    }


def write_control_dict(
    case_dir: Path, config: CaseConfig, start_time: str, end_time: float, dt: float
) -> Path:
    """(Re)write ``system/controlDict`` to run from ``start_time`` to ``end_time`` by ``dt`` (s)."""
    body = {
        "application": layout.SOLVER,
        "startFrom": "startTime",
        "startTime": start_time,
        "stopAt": "endTime",
        "endTime": repr(float(end_time)),
        "deltaT": repr(float(dt)),
        "writeControl": "timeStep",
        "writeInterval": 1,
        "purgeWrite": 0,
        "writeFormat": config.write_format,
        "writePrecision": 17,
        "writeCompression": "off",
        "timeFormat": "general",
        "timePrecision": 15,
        "runTimeModifiable": False,
        "adjustTimeStep": False,
        "functions": _function_objects(config),
    }
    return write_foam(
        Path(case_dir) / layout.CONTROL_DICT, FoamHeader("dictionary", "controlDict", "system"), body
    )


def _dict_file(case_dir: Path, rel: str, body: dict) -> None:
    folder, name = rel.split("/")
    write_foam(case_dir / rel, FoamHeader("dictionary", name, folder), body)


def write_case_dicts(case_dir: str | Path, config: CaseConfig) -> None:
    """(Re)write the discretisation and solution settings (``system/fvSchemes``,
    ``system/fvSolution``) of ``config``: a case written before runs on with them."""
    _dict_file(Path(case_dir), "system/fvSchemes", _fv_schemes(config))
    _dict_file(Path(case_dir), "system/fvSolution", _fv_solution(config))


def _dynamic_mesh_dict(config: CaseConfig) -> dict:
    if not config.moving:
        return {"dynamicFvMesh": "staticFvMesh"}
    walls = config.patches_with("moving_wall")
    return {
        "dynamicFvMesh": "dynamicMotionSolverFvMesh",
        "motionSolverLibs": ['"libfvMotionSolvers.so"'],
        "motionSolver": "displacementLaplacian",
        "displacementLaplacianCoeffs": {"diffusivity": ("quadratic", "inverseDistance", walls)},
    }


_FIELD_CLASSES = {
    layout.VELOCITY: "volVectorField",
    layout.PRESSURE: "volScalarField",
    layout.POINT_DISPLACEMENT: "pointVectorField",
}


def write_field(case_dir: Path, time_name: str, name: str, config: CaseConfig, body: dict) -> Path:
    """Write a field file ``<time>/<name>`` in the case's write format."""
    cls = _FIELD_CLASSES[name]
    header = FoamHeader(cls, name, time_name, config.write_format)
    return write_foam(Path(case_dir) / time_name / name, header, body)


def write_case(case_dir: str | Path, mesh: HexMesh, config: CaseConfig, overwrite: bool = False) -> FoamCase:
    """Write the case directory and return its :class:`FoamCase`.

    Parameters
    ----------
    case_dir : path
        Directory to create. If it exists, ``overwrite=True`` removes it first.
    mesh : HexMesh
        The cavity mesh; every patch needs a role in ``config.patch_roles``.
    config : CaseConfig
    """
    case_dir = Path(case_dir)
    _check_roles(mesh, config)
    if case_dir.exists():
        if not overwrite:
            raise FileExistsError(f"write_case: {case_dir} exists (pass overwrite=True to replace it)")
        shutil.rmtree(case_dir)
    case_dir.mkdir(parents=True)

    poly = PolyMesh.from_hex(mesh, {name: ROLES[r] for name, r in config.patch_roles.items()})
    write_polymesh(case_dir, poly, config.write_format)

    nu = config.fluid.nu
    _dict_file(case_dir, "constant/transportProperties", {"transportModel": "Newtonian", "nu": repr(nu)})
    _dict_file(case_dir, "constant/turbulenceProperties", {"simulationType": "laminar"})
    _dict_file(case_dir, "constant/dynamicMeshDict", _dynamic_mesh_dict(config))
    write_case_dicts(case_dir, config)
    write_control_dict(case_dir, config, layout.INITIAL_TIME, config.dt, config.dt)

    bcs = _field_bcs(config)
    initial = {
        layout.VELOCITY: (Dimensions((0, 1, -1, 0, 0, 0, 0)), _ZERO_VECTOR),  # m/s
        layout.PRESSURE: (Dimensions((0, 2, -2, 0, 0, 0, 0)), Uniform(0.0)),  # kinematic, m^2/s^2
        layout.POINT_DISPLACEMENT: (Dimensions((0, 1, 0, 0, 0, 0, 0)), _ZERO_VECTOR),  # m
    }
    for name, (dims, value) in initial.items():
        if name != layout.POINT_DISPLACEMENT or config.moving:
            body = {"dimensions": dims, "internalField": value, "boundaryField": bcs[name]}
            write_field(case_dir, layout.INITIAL_TIME, name, config, body)
    (case_dir / layout.PARAVIEW_FILE).touch()
    (case_dir / layout.LOG_DIR).mkdir()

    log.info("wrote case %s: %d cells", case_dir, mesh.n_cells)
    return _foam_case(case_dir, mesh, config, poly)


def open_case(case_dir: str | Path, mesh: HexMesh, config: CaseConfig) -> FoamCase:
    """The :class:`FoamCase` of a directory written before by :func:`write_case`.

    Nothing is written; the polyMesh on disk must have the patches, sizes and order
    that ``mesh`` and ``config`` give (else ``ValueError``).
    """
    case_dir = Path(case_dir)
    boundary_file = case_dir / layout.POLYMESH_DIR / "boundary"
    if not boundary_file.is_file():
        raise FileNotFoundError(
            f"open_case: {boundary_file} does not exist; write the case with write_case first"
        )
    _check_roles(mesh, config)
    poly = PolyMesh.from_hex(mesh, {name: ROLES[r] for name, r in config.patch_roles.items()})
    on_disk = read_foam(boundary_file).body
    expected = {p.name: (p.type, p.size, p.start) for p in poly.patches}
    found = {name: (str(p["type"]), int(p["nFaces"]), int(p["startFace"])) for name, p in on_disk.items()}
    if found != expected:
        raise ValueError(f"open_case: {case_dir} holds patches {found}, mesh and config give {expected}")
    return _foam_case(case_dir, mesh, config, poly)


def _check_roles(mesh: HexMesh, config: CaseConfig) -> None:
    missing = sorted(set(mesh.patches) - set(config.patch_roles))
    extra = sorted(set(config.patch_roles) - set(mesh.patches))
    if missing or extra:
        raise ValueError(
            f"config.patch_roles: mesh patches without a role {missing}, roles for absent patches {extra}"
        )
    movers = config.patches_with("moving_wall")
    if len(movers) > 1:
        raise ValueError(f"config.patch_roles: at most one moving_wall patch, got {movers}")


def _foam_case(case_dir: Path, mesh: HexMesh, config: CaseConfig, poly: PolyMesh) -> FoamCase:
    movers = config.patches_with("moving_wall")
    wall = movers[0] if movers else (config.patches_with("rigid_wall") or [layout.WALL_PATCH])[0]
    wall_ids = mesh.patch_point_ids(wall) if wall in mesh.patches else np.zeros(0, np.int64)
    foam_order = patch_point_order(poly.patch_faces(wall)) if wall in mesh.patches else wall_ids
    return FoamCase(
        case_dir=case_dir,
        mesh=mesh,
        polymesh=poly,
        config=config,
        wall_patch=wall,
        wall_point_ids=wall_ids,
        wall_to_foam=np.searchsorted(wall_ids, foam_order),
    )
