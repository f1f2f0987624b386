"""The cavity mesh, its polyMesh conversion, the case configuration and the case writer."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from foam_case import layout
from foam_case.analytic import duct_flow_rate, duct_resistance
from foam_case.case import PRESSURE_SOLVERS, CaseConfig, write_case
from foam_case.foamfile import Uniform, read_foam
from foam_case.mesh import HexMesh, PolyMesh, box_mesh, cell_volumes, face_geometry
from foam_case.units import FluidProperties

FLUID = FluidProperties(rho=970.0, mu=1.0)
A, B, L = 5e-5, 7.5e-4, 1e-2  # half gap, half height, half length (m)


@pytest.fixture(scope="module")
def mesh():
    return box_mesh(A, B, L, 3, 4, 5, grading_z=0.5)


# ---------------------------------------------------------------------------- HexMesh


def test_box_mesh_is_the_quarter_cavity(mesh):
    assert mesh.n_cells == 60
    assert cell_volumes(mesh.points, mesh.cells).sum() == pytest.approx(A * B * L)
    assert set(mesh.patches) == {"wall", "symmetry_x", "symmetry_y", "symmetry_z", "exit"}
    z = np.unique(mesh.points[:, 2])
    assert (z[-1] - z[-2]) / (z[1] - z[0]) == pytest.approx(0.5)  # grading: last/first
    wall = mesh.points[mesh.patch_point_ids("wall")]
    assert np.all(np.isclose(wall[:, 0], A) | np.isclose(wall[:, 1], B))


def test_hexmesh_arrays_are_read_only(mesh):
    with pytest.raises(ValueError):
        mesh.points[0, 0] = 1.0


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda m: dict(points=m.points[:, :2]), "HexMesh.points"),
        (lambda m: dict(cells=m.cells[:, :6]), "HexMesh.cells"),
        (lambda m: dict(cells=m.cells + 10_000), r"HexMesh.cells: point ids must be in"),
        (lambda m: dict(cells=m.cells[:, [4, 5, 6, 7, 0, 1, 2, 3]]), "volume <= 0"),
        (lambda m: dict(patches={"wall": np.zeros((2, 3), int)}), r"HexMesh.patches\['wall'\]"),
    ],
)
def test_hexmesh_rejects_bad_input_naming_the_parameter(mesh, change, message):
    args = dict(points=mesh.points, cells=mesh.cells, patches=mesh.patches) | change(mesh)
    with pytest.raises(ValueError, match=message):
        HexMesh(**args)


@pytest.mark.parametrize(
    "kw, message", [({"nx": 0}, "nx must be an integer >= 1"), ({"x_half": -1.0}, "x_half must be")]
)
def test_box_mesh_rejects_bad_parameters(kw, message):
    args = dict(x_half=A, y_half=B, length=L, nx=2, ny=2, nz=2) | kw
    with pytest.raises(ValueError, match=message):
        box_mesh(**args)


# ---------------------------------------------------------------------------- PolyMesh


def _types(mesh):
    return {name: "patch" for name in mesh.patches}


def test_polymesh_internal_faces_are_upper_triangular_and_point_out_of_owner(mesh):
    poly = PolyMesh.from_hex(mesh, _types(mesh))
    own, nei = poly.owner[: poly.n_internal_faces], poly.neighbour
    assert np.all(own < nei)
    assert np.all(np.diff(own) >= 0)
    same_owner = np.diff(own) == 0
    assert np.all(np.diff(nei)[same_owner] > 0)
    centres, areas = face_geometry(mesh.points, poly.faces.as_quads())
    cc = mesh.cell_centres()
    assert np.all(np.einsum("ij,ij->i", centres - cc[poly.owner], areas) > 0)


def test_polymesh_boundary_faces_are_grouped_by_patch_in_input_order(mesh):
    poly = PolyMesh.from_hex(mesh, _types(mesh))
    assert [p.name for p in poly.patches] == list(mesh.patches)
    for name, quads in mesh.patches.items():
        np.testing.assert_array_equal(np.sort(poly.patch_faces(name), axis=1), np.sort(quads, axis=1))
    wall_normals = face_geometry(mesh.points, poly.patch_faces("wall"))[1]
    x_face = np.isclose(mesh.points[poly.patch_faces("wall")][:, :, 0], A).all(axis=1)
    assert np.all(wall_normals[x_face, 0] > 0)  # out of the fluid, into the solid


def test_polymesh_rejects_uncovered_boundary(mesh):
    partial = {k: v for k, v in mesh.patches.items() if k != "exit"}
    with pytest.raises(ValueError, match="belong to no patch"):
        PolyMesh.from_hex(HexMesh(mesh.points, mesh.cells, partial), _types(mesh))


# ---------------------------------------------------------------------------- config


def test_si_to_kinematic_conversion_is_by_density():
    assert FLUID.nu == pytest.approx(1.0 / 970.0)
    assert FLUID.kinematic_pressure(970.0) == pytest.approx(1.0)
    assert FLUID.stress_si(2.0) == pytest.approx(1940.0)


@pytest.mark.parametrize(
    "kw, message",
    [
        ({"dt": 0.0}, "CaseConfig.dt"),
        ({"pressure_solver": "magic"}, "CaseConfig.pressure_solver"),
        ({"patch_roles": {"wall": "door"}}, "CaseConfig.patch_roles"),
        ({"write_format": "hdf5"}, "CaseConfig.write_format"),
        ({"n_correctors": 0}, "CaseConfig.n_correctors"),
    ],
)
def test_config_rejects_bad_values_naming_them(kw, message):
    with pytest.raises(ValueError, match=message):
        CaseConfig(FLUID, **kw)


def test_fluid_rejects_nonpositive_viscosity():
    with pytest.raises(ValueError, match="FluidProperties.mu"):
        FluidProperties(rho=970.0, mu=0.0)


def test_duct_series_limits():
    """Wide duct -> plane Poiseuille per unit width with the end correction 1 - 0.630 a/b;
    square duct -> 0.4217 x that (tabulated). Each to the digits quoted: half a unit of the
    last (5e-4 a/b = 5e-7; 0.00005 / 0.4217 = 1.2e-4; measured 2.5e-7 and 7.4e-5)."""
    wide = duct_flow_rate(1e-3, 1.0, 1.0, -1.0, quarter=False)
    assert wide == pytest.approx(4 * 1e-9 * 1.0 / 3 * (1 - 0.630 * 1e-3), rel=0.0005 * 1e-3)
    square = 1.0 / duct_resistance(1.0, 1.0, 1.0, quarter=False)
    assert square == pytest.approx(4.0 / 3.0 * 0.4217, rel=0.00005 / 0.4217)


# ---------------------------------------------------------------------------- writer


def test_write_case_writes_a_complete_case(tmp_path, mesh):
    case = write_case(tmp_path / "c", mesh, CaseConfig(FLUID))
    d = case.case_dir
    for rel in [
        "constant/polyMesh/boundary",
        "constant/transportProperties",
        "constant/dynamicMeshDict",
        "system/controlDict",
        "system/fvSchemes",
        "system/fvSolution",
        "0/U",
        "0/p",
        "0/pointDisplacement",
        layout.PARAVIEW_FILE,
    ]:
        assert (d / rel).exists(), rel
    boundary = read_foam(d / "constant/polyMesh/boundary").body
    assert {n: p["type"] for n, p in boundary.items()} == {
        "wall": "wall",
        "symmetry_x": "symmetryPlane",
        "symmetry_y": "symmetryPlane",
        "symmetry_z": "symmetryPlane",
        "exit": "patch",
    }
    assert read_foam(d / "0/U").header.format == "binary"
    assert read_foam(d / "constant/transportProperties").body["nu"] == pytest.approx(FLUID.nu)
    p = read_foam(d / "0/p").body["boundaryField"]
    assert p["wall"]["type"] == "fixedFluxPressure" and p["exit"] == {
        "type": "fixedValue",
        "value": Uniform(0.0),
    }
    assert read_foam(d / "0/U").body["boundaryField"]["wall"]["type"] == "movingWallVelocity"
    pd = read_foam(d / "0/pointDisplacement").body["boundaryField"]
    assert pd["exit"]["type"] == "slip" and pd["symmetry_x"]["type"] == "symmetryPlane"
    dyn = read_foam(d / "constant/dynamicMeshDict").body
    assert dyn["motionSolver"] == "displacementLaplacian"
    assert dyn["displacementLaplacianCoeffs"]["diffusivity"] == ("quadratic", "inverseDistance", ["wall"])
    functions = read_foam(d / "system/controlDict").body["functions"]
    assert functions[layout.SURFACES_FO]["surfaceFormat"] == "raw"
    assert functions[layout.SURFACES_FO]["interpolate"] is False
    # the wall point numbering is a permutation into OpenFOAM's patch point order
    assert sorted(case.wall_to_foam) == list(range(len(case.wall_point_ids)))


def test_roles_give_a_rigid_inlet_case(tmp_path, mesh):
    roles = {
        "wall": "rigid_wall",
        "symmetry_x": "symmetry",
        "symmetry_y": "symmetry",
        "symmetry_z": "inlet",
        "exit": "outlet",
    }
    case = write_case(tmp_path / "c", mesh, CaseConfig(FLUID, patch_roles=roles, inlet_pressure=970.0))
    d = case.case_dir
    assert read_foam(d / "constant/dynamicMeshDict").body["dynamicFvMesh"] == "staticFvMesh"
    assert not (d / "0/pointDisplacement").exists()
    p = read_foam(d / "0/p").body["boundaryField"]
    assert p["symmetry_z"]["value"] == Uniform(1.0)  # 970 Pa / 970 kg/m^3
    assert read_foam(d / "0/U").body["boundaryField"]["wall"] == {"type": "noSlip"}


def test_write_case_refuses_missing_roles_and_existing_dirs(tmp_path, mesh):
    with pytest.raises(ValueError, match="patch_roles"):
        write_case(tmp_path / "c", mesh, CaseConfig(FLUID, patch_roles={"wall": "moving_wall"}))
    write_case(tmp_path / "d", mesh, CaseConfig(FLUID))
    with pytest.raises(FileExistsError):
        write_case(tmp_path / "d", mesh, CaseConfig(FLUID))


@pytest.mark.openfoam
@pytest.mark.parametrize("fmt", ["ascii", "binary"])
def test_checkmesh_accepts_our_polymesh(tmp_path, mesh, fmt):
    case = write_case(tmp_path / "c", mesh, CaseConfig(FLUID, write_format=fmt))
    env = {**os.environ, **layout.FOAM_ENV}
    out = subprocess.run(["checkMesh", "-case", str(case.case_dir)], capture_output=True, text=True, env=env)
    assert out.returncode == 0
    assert "Mesh OK." in out.stdout
    assert f"cells:            {mesh.n_cells}" in out.stdout


@pytest.mark.parametrize("name", sorted(PRESSURE_SOLVERS))
def test_every_pressure_solver_preset_writes(tmp_path, mesh, name):
    case = write_case(tmp_path / "c", mesh, CaseConfig(FLUID, pressure_solver=name))
    solvers = read_foam(case.case_dir / "system/fvSolution").body["solvers"]
    assert solvers["p"]["solver"] == PRESSURE_SOLVERS[name]["solver"]


def test_foam_case_stands_alone():
    """foam_case imports neither solid, orchestrator nor scikit-fem."""
    code = "import sys, foam_case; print(sorted(m for m in sys.modules if m.split('.')[0] in ('solid', 'orchestrator', 'skfem')))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
