"""The one-step runner: Picard reruns from t_n, accept, pruning, and each failure's exception.

All tests run real pimpleFoam on a 48-cell cavity (well under a second per run).
"""

from __future__ import annotations

import numpy as np
import pytest

from foam_case import case as case_module
from foam_case import layout
from foam_case import runner as runner_module
from foam_case.case import CaseConfig, write_case
from foam_case.errors import (
    FoamError,
    FoamFatalError,
    MissingOutputError,
    NegativeCellVolumeError,
    SolverNotConvergedError,
    StepNotRunError,
)
from foam_case.mesh import box_mesh
from foam_case.runner import FoamRunner
from foam_case.units import FluidProperties

pytestmark = pytest.mark.openfoam  # skipped without OpenFOAM: tests/conftest.py

A, B, L = 5e-5, 7.5e-4, 1e-2
DT = 1e-4
MESH = box_mesh(A, B, L, 2, 4, 6)


def _runner(tmp_path, **config):
    return FoamRunner(write_case(tmp_path / "case", MESH, CaseConfig(FluidProperties(970.0, 1.0), **config)))


def _squeeze(runner, fraction):
    """Wall displacement closing the gap by ``fraction`` of the half gap (affine in x)."""
    d = np.zeros((len(runner.wall_point_ids), 3))
    d[:, 0] = -fraction * MESH.points[runner.wall_point_ids, 0]
    return d


def _times(case_dir):
    return sorted(p.name for p in case_dir.iterdir() if p.name[0].isdigit())


def test_picard_reruns_start_from_the_same_state(tmp_path):
    r = _runner(tmp_path)
    first = r.step(0.0, DT, _squeeze(r, 0.01))
    other = r.step(0.0, DT, _squeeze(r, 0.02))
    again = r.step(0.0, DT, _squeeze(r, 0.01))
    assert other.centre_pressure == pytest.approx(2 * first.centre_pressure, rel=0.05)  # Stokes: linear
    np.testing.assert_allclose(
        again.face_traction, first.face_traction, rtol=1e-9, atol=1e-9 * np.abs(first.face_traction).max()
    )
    assert again.exit_flow_rate == pytest.approx(first.exit_flow_rate, rel=1e-9)
    assert _times(r.case_dir) == ["0", "0.0001"]
    assert again.log_path.is_file() and again.log_path != first.log_path


def test_accept_advances_time_and_prunes_what_a_restart_does_not_need(tmp_path):
    r = _runner(tmp_path, paraview_interval=2)
    for n in range(1, 4):
        with pytest.raises(ValueError, match="not the accepted time"):
            r.step(r.time + DT, DT, _squeeze(r, 0.01 * n))
        r.step(r.time, DT, _squeeze(r, 0.02 * n))  # a Picard iteration ...
        r.step(r.time, DT, _squeeze(r, 0.01 * n))  # ... and the converged one
        r.accept()
    assert r.time == pytest.approx(3 * DT)
    # 0 (initial), 0.0002 (ParaView interval 2) and the restart time 0.0003
    assert _times(r.case_dir) == ["0", "0.0002", "0.0003"]
    restart = r.case_dir / "0.0003"
    for name in ("U", "p", "phi", "meshPhi", "Uf", "pointDisplacement", "polyMesh/points"):
        assert (restart / name).exists(), name
    assert (r.case_dir / layout.PARAVIEW_FILE).exists()
    # one log per accepted step: the accepted iteration's
    logs = sorted(p.name for p in (r.case_dir / layout.LOG_DIR).iterdir())
    assert logs == [f"step{k:06d}_iter001.log" for k in (1, 2, 3)]
    with pytest.raises(RuntimeError, match="no successful step"):
        r.accept()


def test_attach_and_resume_continue_an_interrupted_run(tmp_path):
    r = _runner(tmp_path)
    for n in (1, 2):
        r.step(r.time, DT, _squeeze(r, 0.01 * n))
        r.accept()
    reference = r.step(r.time, DT, _squeeze(r, 0.03))  # step 3, then the process "dies"
    config = CaseConfig(FluidProperties(970.0, 1.0))
    again = FoamRunner.attach(r.case_dir, MESH, config)
    again.resume(r.time_name, 2)
    assert again.time == pytest.approx(2 * DT)
    res = again.step(again.time, DT, _squeeze(again, 0.03))
    np.testing.assert_array_equal(res.face_traction, reference.face_traction)
    with pytest.raises(FileNotFoundError, match="no time directory"):
        again.resume("0.5", 5)
    with pytest.raises(ValueError, match="open_case"):
        FoamRunner.attach(r.case_dir, box_mesh(A, B, L, 2, 4, 7), config)


def test_result_shapes_and_point_values(tmp_path):
    r = _runner(tmp_path)
    res = r.step(0.0, DT, _squeeze(r, 0.01))
    n_faces, n_points = len(MESH.patches["wall"]), len(r.wall_point_ids)
    assert res.face_traction.shape == res.face_centres.shape == (n_faces, 3)
    assert res.point_traction.shape == res.point_force.shape == (n_points, 3)
    np.testing.assert_allclose(res.point_force.sum(axis=0), res.force, rtol=1e-12)
    np.testing.assert_allclose(res.face_areas.sum(), (A * 0.99 + B) * L, rtol=1e-12)
    assert res.exit_velocity[2] > 0 and res.centre_pressure > 0 and res.wall_time > 0


def test_bad_displacement_is_rejected_before_running(tmp_path):
    r = _runner(tmp_path)
    with pytest.raises(ValueError, match=r"wall_displacement must be finite with shape"):
        r.step(0.0, DT, np.zeros((3, 3)))
    with pytest.raises(ValueError, match="dt must be"):
        r.step(0.0, -DT, _squeeze(r, 0.0))


# ------------------------------------------------------------------------- failures


def _assert_names_case_and_log(err: FoamError, r: FoamRunner):
    assert err.case_dir == r.case_dir and err.log_path is not None and err.log_path.is_file()
    assert str(r.case_dir) in str(err) and str(err.log_path) in str(err)


def _assert_still_runs(r):
    """The case is intact: the same step runs normally afterwards."""
    res = r.step(0.0, DT, _squeeze(r, 0.01))
    assert np.isfinite(res.centre_pressure)


def test_fatal_error_from_a_corrupted_dictionary(tmp_path):
    r = _runner(tmp_path)
    schemes = r.case_dir / "system/fvSchemes"
    good = schemes.read_bytes()
    schemes.write_bytes(good.replace(b"Gauss linear;", b"Gauss nonsense;", 1))
    with pytest.raises(FoamFatalError, match="FOAM FATAL") as info:
        r.step(0.0, DT, _squeeze(r, 0.01))
    _assert_names_case_and_log(info.value, r)
    schemes.write_bytes(good)
    _assert_still_runs(r)


def test_inverting_wall_motion_raises_negative_volume(tmp_path):
    r = _runner(tmp_path)
    d = np.zeros((len(r.wall_point_ids), 3))
    d[:, 0] = -3 * A * np.isclose(MESH.points[r.wall_point_ids, 0], A)  # wall crosses x = 0
    with pytest.raises(NegativeCellVolumeError, match="volume <= 0") as info:
        r.step(0.0, DT, d)
    _assert_names_case_and_log(info.value, r)
    _assert_still_runs(r)


def test_solver_hitting_max_iterations(tmp_path):
    r = _runner(tmp_path, max_iterations=1)
    with pytest.raises(SolverNotConvergedError, match="hit maxIter 1") as info:
        r.step(0.0, DT, _squeeze(r, 0.01))
    _assert_names_case_and_log(info.value, r)


def test_step_that_does_not_advance_time(tmp_path, monkeypatch):
    r = _runner(tmp_path)

    def no_step(case_dir, config, start_time, end_time, dt):
        return case_module.write_control_dict(case_dir, config, start_time, float(start_time), dt)

    monkeypatch.setattr(runner_module, "write_control_dict", no_step)
    with pytest.raises(StepNotRunError, match="no 'Time =' line") as info:
        r.step(0.0, DT, _squeeze(r, 0.01))
    _assert_names_case_and_log(info.value, r)
    monkeypatch.undo()
    _assert_still_runs(r)


def test_missing_wall_output(tmp_path, monkeypatch):
    r = _runner(tmp_path)
    monkeypatch.setattr(case_module, "_function_objects", lambda config: {})
    with pytest.raises(MissingOutputError, match="missing surface output") as info:
        r.step(0.0, DT, _squeeze(r, 0.01))
    _assert_names_case_and_log(info.value, r)
    monkeypatch.undo()
    _assert_still_runs(r)


# --------------------------------------------------------------------------- given mesh motion


def _affine_motion(d):
    """Every point of MESH moves as x -> (1 - f) x, with f read off the wall displacement of
    :func:`_squeeze` (a stand-in for the orchestrator's harmonic extension)."""
    x_wall = MESH.points[np.unique(MESH.patches["wall"]), 0]
    f = -d[:, 0].sum() / x_wall.sum()
    u = np.zeros_like(MESH.points)
    u[:, 0] = -f * MESH.points[:, 0]
    return u


def _moving_runner(tmp_path, motion=_affine_motion, **config):
    case = write_case(
        tmp_path / "case", MESH, CaseConfig(FluidProperties(970.0, 1.0), mesh_motion="harmonic", **config)
    )
    return FoamRunner(case, mesh_motion=motion)


def test_a_given_mesh_motion_is_the_mesh_openfoam_runs_on(tmp_path):
    """The mesh at t_n + dt is exactly the initial points plus the motion (points0, zero
    pointDisplacement); kept directories lose points0 on accept, so OpenFOAM reads it
    only from t_n; attach takes the motion too."""
    r = _moving_runner(tmp_path, paraview_interval=1)
    res = r.step(0.0, DT, _squeeze(r, 0.3))
    moved = MESH.points + _affine_motion(_squeeze(r, 0.3))
    points = runner_module.read_foam(r.case_dir / r.pending_time_name / "polyMesh" / "points").body
    np.testing.assert_array_equal(points, moved)
    np.testing.assert_allclose(res.face_areas.sum(), (A * 0.7 + B) * L, rtol=1e-12)
    r.accept()
    assert (r.case_dir / "0" / layout.POINT_DISPLACEMENT).is_file()
    assert not (r.case_dir / "0" / "polyMesh").exists()  # only points0 was there
    r.step(r.time, DT, _squeeze(r, 0.35))
    r.accept()
    kept = r.case_dir / "0.0001" / "polyMesh"
    assert (kept / "points").is_file() and not (kept / "points0").exists()
    config = CaseConfig(FluidProperties(970.0, 1.0), mesh_motion="harmonic", paraview_interval=1)
    again = FoamRunner.attach(r.case_dir, MESH, config, mesh_motion=_affine_motion)
    again.resume(r.time_name, 2)
    again.step(again.time, DT, _squeeze(again, 0.4))
    points = runner_module.read_foam(again.case_dir / again.pending_time_name / "polyMesh" / "points").body
    np.testing.assert_array_equal(points, MESH.points + _affine_motion(_squeeze(again, 0.4)))


def test_mesh_motion_is_required_exactly_where_the_runner_uses_it(tmp_path):
    case = write_case(tmp_path / "h", MESH, CaseConfig(FluidProperties(970.0, 1.0), mesh_motion="harmonic"))
    with pytest.raises(ValueError, match="needs a mesh_motion"):
        FoamRunner(case)
    case = write_case(tmp_path / "l", MESH, CaseConfig(FluidProperties(970.0, 1.0)))
    with pytest.raises(ValueError, match="takes none"):
        FoamRunner(case, mesh_motion=_affine_motion)


def test_a_mesh_motion_that_misses_the_wall_is_refused_before_running(tmp_path):
    """A motion made for another wall (here: moving nothing) or of the wrong shape raises
    ValueError before OpenFOAM runs."""
    for name, motion in (
        ("still", lambda d: np.zeros_like(MESH.points)),
        ("short", lambda d: np.zeros((3, 3))),
    ):
        r = _moving_runner(tmp_path / name, motion)
        with pytest.raises(ValueError, match="mesh_motion"):
            r.step(0.0, DT, _squeeze(r, 0.1))
        assert not list((r.case_dir / layout.LOG_DIR).glob("*.log"))
        assert r.pending_time_name is None
