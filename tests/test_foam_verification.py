"""Verification of the fluid case against exact solutions (real pimpleFoam, coarse meshes).

Geometry: the default quarter cavity, half gap a = 0.05 mm (x), half height b = 0.75 mm (y),
half length L = 10 mm (z); fluid rho = 970 kg/m^3, mu = 1 Pa s (Stokes-like: Re < 0.1).
"""

from __future__ import annotations

import os
import subprocess

import numpy as np
import pytest

from foam_case import case as case_module
from foam_case import layout
from foam_case.analytic import duct_flow_rate, squeeze_centre_pressure
from foam_case.case import CaseConfig, write_case
from foam_case.foamfile import Uniform, read_foam, write_foam
from foam_case.mesh import HexMesh, box_mesh
from foam_case.runner import FoamRunner
from foam_case.units import FluidProperties

pytestmark = pytest.mark.openfoam  # skipped without OpenFOAM: tests/conftest.py

A, B, L = 5e-5, 7.5e-4, 1e-2
FLUID = FluidProperties(rho=970.0, mu=1.0)
DT = 1e-4  # s; 40 viscous times a^2/nu: each step is quasi-steady
RIGID_DUCT = {
    "wall": "rigid_wall",
    "symmetry_x": "symmetry",
    "symmetry_y": "symmetry",
    "symmetry_z": "inlet",
    "exit": "outlet",
}


def _closing_gap(points, wall_ids, delta):
    """Affine wall motion x -> x (1 - delta / a): the section stays a rectangle of half gap a - delta."""
    d = np.zeros((len(wall_ids), 3))
    d[:, 0] = -delta * points[wall_ids, 0] / A
    return d


def test_poiseuille_flow_rate_matches_the_duct_series(tmp_path):
    """Steady pressure-driven flow through the rigid cavity.

    Reference: exact rectangular-duct series (White, Viscous Fluid Flow, 3-48) for the
    quarter section, dp = 1 MPa over L. Tolerance: flow rate within 1 %; the wall force
    balances the pressure drop, dp a b, within 1e-4 (traction sign and units).
    Mesh 10 x 20 x 8, y graded 10:1 towards the top wall.
    """
    dp = 1e6
    mesh = box_mesh(A, B, L, 10, 20, 8, grading_y=0.1)
    runner = FoamRunner(
        write_case(tmp_path / "c", mesh, CaseConfig(FLUID, patch_roles=RIGID_DUCT, inlet_pressure=dp))
    )
    for _ in range(5):  # pseudo-time to the steady state
        res = runner.step(runner.time, DT)
        runner.accept()
    exact = duct_flow_rate(A, B, FLUID.mu, -dp / L)
    assert res.exit_flow_rate == pytest.approx(exact, rel=0.01)
    assert res.force[2] == pytest.approx(dp * A * B, rel=1e-4)  # drag on the solid is +z
    assert res.exit_velocity[2] > 0


def test_squeeze_flow_matches_lubrication_theory(tmp_path):
    """Uniform inward motion of the side wall pumps fluid out of the exit.

    The gap closes by 1 % of the half gap over 3 steps at constant speed w.
    References: lubrication p(0) = R' q L^2 / 2 with R' the exact duct resistance of the
    current gap and q = w b the area loss rate, within 3 % (measured 1.1 %); exit flow
    rate = cavity volume loss rate w b L (FV mass conservation, to the pressure solver's
    tolerance), within 5e-12 (measured 5.8e-13).
    Mesh 8 x 24 x 20.
    """
    mesh = box_mesh(A, B, L, 8, 24, 20)
    runner = FoamRunner(write_case(tmp_path / "c", mesh, CaseConfig(FLUID)))
    n_steps, delta = 3, 0.01 * A
    for n in range(1, n_steps + 1):
        res = runner.step(
            runner.time, DT, _closing_gap(mesh.points, runner.wall_point_ids, delta * n / n_steps)
        )
        runner.accept()
    w = delta / n_steps / DT
    lubrication = squeeze_centre_pressure(A - delta, B, FLUID.mu, w * B, L)
    assert res.centre_pressure == pytest.approx(lubrication, rel=0.03)
    assert res.exit_flow_rate == pytest.approx(w * B * L, rel=5e-12)


@pytest.mark.parametrize("ddt", ["Euler", "backward"])
def test_n_one_step_runs_equal_one_n_step_run(tmp_path, ddt):
    """Restart exactness: 4 runner steps (4 processes) vs one pimpleFoam run of 4 steps.

    The side wall (alone: the top face is a symmetry plane here, so the wall motion may be
    uniform) moves linearly in time; the single run gets it from a uniformFixedValue
    table. With backward ddt the restart needs the old-old fields too.
    Reference: the single run. Tolerance: U, p and points within relative 1e-6.
    """
    box = box_mesh(A, B, L, 4, 8, 10)
    side, top = np.split(box.patches["wall"], [8 * 10])
    mesh = HexMesh(box.points, box.cells, {**box.patches, "wall": side, "top": top})
    roles = dict(case_module.DEFAULT_ROLES, top="symmetry")
    config = CaseConfig(FLUID, patch_roles=roles, ddt_scheme=ddt)
    n, delta = 4, 0.01 * A
    stepped = FoamRunner(write_case(tmp_path / "stepped", mesh, config))
    for k in range(1, n + 1):
        d = np.zeros((len(stepped.wall_point_ids), 3))
        d[:, 0] = -delta * k / n
        stepped.step(stepped.time, DT, d)
        stepped.accept()

    single = write_case(tmp_path / "single", mesh, config).case_dir
    pd_path = single / "0" / layout.POINT_DISPLACEMENT
    pd = read_foam(pd_path)
    pd.body["boundaryField"]["wall"] = {
        "type": "uniformFixedValue",
        "uniformValue": ("table", [[0.0, [0.0, 0.0, 0.0]], [n * DT, [-delta, 0.0, 0.0]]]),
        "value": Uniform((0.0, 0.0, 0.0)),
    }
    write_foam(pd_path, pd.header, pd.body)
    case_module.write_control_dict(single, config, layout.INITIAL_TIME, n * DT, DT)
    env = {**os.environ, **layout.FOAM_ENV}
    subprocess.run([layout.SOLVER, "-case", str(single)], check=True, capture_output=True, env=env)

    t = stepped.time_name
    for name in ("U", "p", "polyMesh/points"):
        got, want = (read_foam(d / t / name).body for d in (stepped.case_dir, single))
        got, want = (x["internalField"] if isinstance(x, dict) else x for x in (got, want))
        assert np.max(np.abs(got - want)) <= 1e-6 * np.max(np.abs(want)), name


def _openfoam_wall_force(case_dir, time_name, rho):
    """Force and moment about the origin on the wall patch, as OpenFOAM's own ``forces``
    function object computes them (its patch normals, boundary p and viscous stress)."""
    func = f"forcesIncompressible(patches=(wall), rhoInf={rho!r}, CofR=(0 0 0))"
    env = {**os.environ, **layout.FOAM_ENV}
    subprocess.run(
        [layout.SOLVER, "-case", str(case_dir), "-postProcess", "-time", time_name, "-func", func],
        check=True,
        capture_output=True,
        env=env,
    )
    (force_dat,) = (case_dir / "postProcessing").glob("forces*/*/force.dat")
    (moment_dat,) = (case_dir / "postProcessing").glob("forces*/*/moment.dat")

    def totals(path):
        row = [x for x in path.read_text().splitlines() if x and not x.startswith("#")][-1]
        return np.array(row.split("(")[1].split(")")[0].split(), dtype=float)  # (total_x y z)

    return totals(force_dat), totals(moment_dat)


def test_wall_traction_is_rho_p_n_minus_tau_w_as_openfoam_integrates_it(tmp_path):
    """Traction on the solid, t = rho (p n - tau_w) with n out of the fluid, against
    OpenFOAM's independent ``forces`` function object on the same time step.

    The side wall bulges inwards (u_x = -0.2 x (1 - (z/L)^2): normals off the axes, the
    interior by harmonic extension) over an exit pressure of 1234 Pa, so pressure and wall
    shear (the squeezed fluid drags the wall towards the exit) both load every wall face.
    Reference: OpenFOAM's pressure + viscous force and moment about the origin on the wall
    patch (its own face normals, boundary pressure and rho nu_eff dev(2 D)), which the
    runner's raw-surface reading, normals and kinematic -> Pa conversion must reproduce
    face by face: the moment weighs each face's force by its position. Both sum the same
    doubles in another order: measured 7e-16 of |F| and 4e-16 of |M|; tolerance 1e-13
    (round-off of ~200 face terms), so one face with a wrong sign or area would fail.
    The axial force is the shear alone (pressure has no z component on these walls) and
    points to the exit (+z): the wall-shear sign is checked on its own.
    """
    mesh = box_mesh(A, B, L, 4, 6, 8)
    runner = FoamRunner(write_case(tmp_path / "c", mesh, CaseConfig(FLUID, outlet_pressure=1234.0)))
    wall = mesh.points[runner.wall_point_ids]
    d = np.zeros_like(wall)
    d[:, 0] = -0.2 * wall[:, 0] * (1 - (wall[:, 2] / L) ** 2)
    res = runner.step(0.0, DT, d)
    force, moment = _openfoam_wall_force(runner.case_dir, runner.pending_time_name, FLUID.rho)
    ours = res.face_traction * res.face_areas[:, None]
    np.testing.assert_allclose(ours.sum(axis=0), force, rtol=0, atol=1e-13 * np.linalg.norm(force))
    np.testing.assert_allclose(
        np.cross(res.face_centres, ours).sum(axis=0), moment, rtol=0, atol=1e-13 * np.linalg.norm(moment)
    )
    assert not np.allclose(res.face_normals, np.round(res.face_normals))  # bulged: tilted normals
    assert res.force[2] > 1e-3 * np.linalg.norm(res.force)  # drag towards the exit
