"""A fluid without inertia (``CaseConfig.inertia = False``): what it drops, what it saves.

Each rerun of a step starts from the previous run's fields, which are also its old time,
so the ddt term becomes a pseudo-time term: the flow it converges to is the step's
quasi-steady (inertia-free) flow. All tests run pimpleFoam on a 288-cell box cavity.
"""

from __future__ import annotations

import numpy as np
import pytest

from foam_case import layout
from foam_case.case import CaseConfig, write_case
from foam_case.mesh import box_mesh
from foam_case.runner import FoamRunner
from foam_case.units import FluidProperties
from orchestrator.models.foam_fluid import SQUEEZE_FLOW_LOOPS

pytestmark = pytest.mark.openfoam  # skipped without OpenFOAM: tests/conftest.py

A, B, L = 5e-5, 7.5e-4, 1e-2
DT = 1e-3
MESH = box_mesh(A, B, L, 4, 6, 12)
LOOPS = SQUEEZE_FLOW_LOOPS  # the orchestrator's outer-loop settings
CONVERGED = dict(LOOPS, n_outer_correctors=300, outer_tolerance=1e-8)
CLOSURES = (0.01, 0.03, 0.06)  # of the half gap, at the ends of steps 1-3


def _runner(tmp_path, name, mu=0.1, **config):
    cfg = CaseConfig(FluidProperties(970.0, mu), dt=DT, ddt_scheme="backward", **(LOOPS | config))
    return FoamRunner(write_case(tmp_path / name, MESH, cfg))


def _squeeze(runner, fraction):
    d = np.zeros((len(runner.wall_point_ids), 3))
    d[:, 0] = -fraction * MESH.points[runner.wall_point_ids, 0]
    return d


def _third_step(runner, reruns):
    """Steps 1 and 2 accepted (each run ``reruns`` times), step 3's runs."""
    for f in CLOSURES[:2]:
        for _ in range(reruns):
            runner.step(runner.time, DT, _squeeze(runner, f))
        runner.accept()
    return [runner.step(runner.time, DT, _squeeze(runner, CLOSURES[2])) for _ in range(reruns)]


def test_without_inertia_a_rerun_goes_on_from_the_last_iterate(tmp_path):
    """Measured: 49 outer loops from t_n, 17 for a rerun with the same wall, 21 with the
    wall moved by 1/600 of the step's closure (a late Picard iteration). The first run of
    a step still carries inertia (its pseudo-time starts from t_n's flow); a rerun is at
    the quasi-steady flow to the loops' tolerance."""
    r = _runner(tmp_path, "qs", inertia=False)
    first, same = _third_step(r, 2)
    moved = r.step(r.time, DT, _squeeze(r, CLOSURES[2] * (1 + 1 / 600)))
    assert same.outer_loops <= first.outer_loops / 2
    assert moved.outer_loops <= first.outer_loops / 2
    converged = _third_step(_runner(tmp_path, "ref", inertia=False, **CONVERGED), 2)[-1]
    # measured 2.1e-5 (the loops stop at a residual of 1e-5); the first run is 4.1e-3 off
    assert same.centre_pressure == pytest.approx(converged.centre_pressure, rel=4e-5)
    assert first.centre_pressure / converged.centre_pressure - 1 > 1e-3


def test_with_inertia_every_rerun_starts_from_t_n(tmp_path):
    r = _runner(tmp_path, "transient")
    first, again = _third_step(r, 2)
    assert again.outer_loops == first.outer_loops
    assert again.centre_pressure == first.centre_pressure


def test_dropping_inertia_moves_the_pressure_in_proportion_to_the_inertia_dropped(tmp_path):
    """The dropped du/dt relative to viscosity is a^2 / (nu dt): 0.024 at mu = 0.1 Pa s and
    0.24 at 0.01. Measured: the centre pressure of the converged step moves by -0.22 % and
    -2.14 % (ratio 9.76 for 10), the exit flow by 1e-7 and 1e-6 (the wall sets it)."""
    shifts = []
    for mu in (0.1, 0.01):
        (transient,) = _third_step(_runner(tmp_path, f"t{mu}", mu, **CONVERGED), 1)
        quasi = _third_step(_runner(tmp_path, f"q{mu}", mu, inertia=False, **CONVERGED), 2)[-1]
        shifts.append(quasi.centre_pressure / transient.centre_pressure - 1)
        assert quasi.exit_flow_rate == pytest.approx(transient.exit_flow_rate, rel=1e-5)
    assert shifts[0] == pytest.approx(-0.0022, rel=0.05)
    assert shifts[1] / shifts[0] == pytest.approx(10, rel=0.05)


def test_accepted_fields_come_back_for_kept_times_and_resumed_steps(tmp_path):
    r = _runner(tmp_path, "qs", inertia=False, paraview_interval=1)
    r.step(0.0, DT, _squeeze(r, 0.01))
    r.accept()
    t1 = r.case_dir / r.time_name
    accepted = {n: (t1 / n).read_bytes() for n in ("U", "Uf", "p", "U_0", "Uf_0")}
    first = r.step(r.time, DT, _squeeze(r, 0.03))
    r.step(r.time, DT, _squeeze(r, 0.03))  # overwrites t1's start fields with the iterate's
    assert (t1 / "U").read_bytes() != accepted["U"]
    # the process dies here; a new runner resumes step 2 from the accepted fields
    again = FoamRunner.attach(r.case_dir, MESH, r.case.config)
    again.resume(t1.name, 1)
    assert {n: (t1 / n).read_bytes() for n in accepted} == accepted
    res = again.step(again.time, DT, _squeeze(again, 0.03))
    np.testing.assert_array_equal(res.face_traction, first.face_traction)
    again.step(again.time, DT, _squeeze(again, 0.03))
    again.accept()
    # t1 is kept for ParaView with its own fields, not the last iterate's start
    assert {n: (t1 / n).read_bytes() for n in accepted} == accepted
    assert not (r.case_dir / layout.ACCEPTED_DIR / t1.name).exists()
