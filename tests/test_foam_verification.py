"""Verification of the fluid case against exact solutions (real pimpleFoam, coarse meshes).

Geometry: the default quarter cavity, half gap a = 0.05 mm (x), half height b = 0.75 mm (y),
half length L = 10 mm (z); fluid rho = 970 kg/m^3, mu = 1 Pa s (Stokes-like: Re < 0.1).
"""

from __future__ import annotations

import os
import shutil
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

pytestmark = [
    pytest.mark.openfoam,
    pytest.mark.skipif(shutil.which(layout.SOLVER) is None, reason="pimpleFoam not on PATH"),
]

A, B, L = 5e-5, 7.5e-4, 1e-2
FLUID = FluidProperties(rho=970.0, mu=1.0)
DT = 1e-4  # s; 40 viscous times a^2/nu: each step is quasi-steady
RIGID_DUCT = {"wall": "rigid_wall", "symmetry_x": "symmetry", "symmetry_y": "symmetry",
              "symmetry_z": "inlet", "exit": "outlet"}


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
    runner = FoamRunner(write_case(tmp_path / "c", mesh, CaseConfig(FLUID, patch_roles=RIGID_DUCT, inlet_pressure=dp)))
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
    current gap and q = w b the area loss rate, within 3 %; exit flow rate = cavity
    volume loss rate w b L (FV mass conservation), within 0.5 %.
    Mesh 8 x 24 x 20.
    """
    mesh = box_mesh(A, B, L, 8, 24, 20)
    runner = FoamRunner(write_case(tmp_path / "c", mesh, CaseConfig(FLUID)))
    n_steps, delta = 3, 0.01 * A
    for n in range(1, n_steps + 1):
        res = runner.step(runner.time, DT, _closing_gap(mesh.points, runner.wall_point_ids, delta * n / n_steps))
        runner.accept()
    w = delta / n_steps / DT
    lubrication = squeeze_centre_pressure(A - delta, B, FLUID.mu, w * B, L)
    assert res.centre_pressure == pytest.approx(lubrication, rel=0.03)
    assert res.exit_flow_rate == pytest.approx(w * B * L, rel=0.005)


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


def test_uniform_pressure_gives_p_n_into_the_solid_in_pascal(tmp_path):
    """Fluid at rest under a uniform 1234 Pa (the exit pressure; the wall does not move).

    Reference: traction on the solid = p n, n the unit normal out of the fluid, i.e. +x on
    the side wall and +y on the top wall, in Pa; resultant p times the projected areas.
    Tolerance: 1e-6 relative.
    """
    p = 1234.0
    mesh = box_mesh(A, B, L, 2, 4, 6)
    runner = FoamRunner(write_case(tmp_path / "c", mesh, CaseConfig(FLUID, outlet_pressure=p)))
    res = runner.step(0.0, DT, np.zeros((len(runner.wall_point_ids), 3)))
    side = np.isclose(res.face_centres[:, 0], A)
    np.testing.assert_allclose(res.face_traction[side], np.tile([p, 0, 0], (side.sum(), 1)), rtol=1e-6, atol=1e-6 * p)
    np.testing.assert_allclose(res.face_traction[~side], np.tile([0, p, 0], ((~side).sum(), 1)), rtol=1e-6, atol=1e-6 * p)
    np.testing.assert_allclose(res.force, [p * B * L, p * A * L, 0.0], rtol=1e-6, atol=1e-6 * p * A * L)
    np.testing.assert_allclose(res.point_traction, res.point_force / (res.point_force / res.point_traction), rtol=1e-12)
    assert res.centre_pressure == pytest.approx(p, rel=1e-6)
