"""The orchestrator's fluid step: the outer loops stop where the step is converged.

The cavity flow is driven by the wall, so an error left in U shows in the pressure
equation's residual, and the PIMPLE loops can stop on it (``SQUEEZE_FLOW_LOOPS``) instead
of running a fixed 50. Reference: the same step converged by 600 outer loops.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from foam_case.case import CaseConfig, write_case, write_case_dicts
from foam_case.mesh import box_mesh
from foam_case.runner import FoamRunner
from foam_case.units import FluidProperties
from orchestrator.coupling.mesh_motion import HarmonicExtension
from orchestrator.models.foam_fluid import SQUEEZE_FLOW_LOOPS

pytestmark = pytest.mark.openfoam

A, B, L = 5e-5, 7.5e-4, 1e-2  # m: the default cavity's half gap, half height, half length
PERIOD = 0.1  # s
DT = PERIOD / 36


def _squeeze(points: np.ndarray, t: float) -> np.ndarray:
    """The wall closing by 0.3 sin(omega t) of the half gap at z = 0, half that at the exit."""
    d = np.zeros_like(points)
    d[:, 0] = -0.3 * np.sin(2 * np.pi * t / PERIOD) * points[:, 0] * (1 - 0.5 * points[:, 2] / L)
    return d


def test_the_squeeze_step_stops_its_outer_loops_converged(tmp_path):
    """Fourth step of a squeeze (4 x 12 x 40 cells, rho 970 kg/m^3, mu 4.5 Pa s, dt = T/36).
    With SQUEEZE_FLOW_LOOPS the centre pressure is within 2e-5 of the converged step
    (measured 6.8e-6; the old fixed 50 loops: 6.4e-7), the exit flow within 2e-5 (measured
    8.0e-6, the pressure solves' 5 % relative tolerance), in at most 35 loops (measured 29).
    The issue's bound is 1e-3."""
    mesh = box_mesh(A, B, L, 4, 12, 40)
    config = CaseConfig(FluidProperties(970.0, 4.5), dt=DT, mesh_motion="harmonic", **SQUEEZE_FLOW_LOOPS)
    case = write_case(tmp_path / "case", mesh, config)
    motion = HarmonicExtension.for_case(mesh, config)
    runner = FoamRunner(case, mesh_motion=motion)
    wall = mesh.points[runner.wall_point_ids]
    for k in range(3):
        runner.step(k * DT, DT, _squeeze(wall, (k + 1) * DT))
        runner.accept()

    def step4(cfg: CaseConfig):
        write_case_dicts(case.case_dir, cfg)
        r = FoamRunner(replace(case, config=cfg), mesh_motion=motion)
        r.resume(runner.time_name, 3)
        return r.step(runner.time, DT, _squeeze(wall, 4 * DT))

    ref = step4(replace(config, n_outer_correctors=600, outer_tolerance=0.0, pressure_rel_tol=0.0))
    new = step4(config)
    old = step4(CaseConfig(config.fluid, dt=DT, mesh_motion="harmonic"))
    err = {
        name: (
            abs(r.centre_pressure / ref.centre_pressure - 1),
            abs(r.exit_flow_rate / ref.exit_flow_rate - 1),
        )
        for name, r in (("new", new), ("old", old))
    }
    assert err["new"][0] < 2e-5
    assert err["new"][1] < 2e-5
    assert new.outer_loops <= 35
