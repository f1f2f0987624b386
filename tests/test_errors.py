"""Errors: a scene whose dry section cannot reach its peak is refused up front, naming the
amplitude; participant failures are run failures; sweeps have their own errors.

Reference figures (default geometry and 27-node elements, measured): the dry cross-section's
side walls reach 95 % closure at A/H = -0.02530 (draft mesh), -0.02571 (coarse), -0.02584
(medium); at A/H = -0.0125 the closure is 0.4437 (coarse; its extrapolated mesh limit is
0.4403, bench/dry_section.py).
"""

import json
from pathlib import Path

import pytest

from orchestrator.coupling.participants import SolidFailed
from orchestrator.models import feasibility
from orchestrator.models.driver import CLOSURE_LIMIT, RunFailed
from orchestrator.models.feasibility import FeasibilityCheck, InfeasibleScene, dry_ramp
from orchestrator.models.section_cache import CACHE_ENV
from orchestrator.models.slice import CrossSectionModel
from orchestrator.problem.mesh import build_meshes
from orchestrator.problem.scene import SceneError, load_scene
from orchestrator.workflows import simulate
from orchestrator.workflows.simulate import run_scene
from orchestrator.workflows.sweep import SweepError, SweepFileError, load_sweep

DEFAULT = "cases/default.toml"


def scene(*overrides):
    return load_scene(DEFAULT, list(overrides))


# ------------------------------------------------------------------ the feasibility check
def test_default_scene_and_the_reference_range_pass():
    """The default scene (A/H = -0.0125, coarse) passes with closure 0.4437 at its peak
    (the measured value, 4 digits); |A/H| = 0.015, the reference study's largest, passes."""
    ramp = FeasibilityCheck().check(scene())
    assert ramp.kind == "" and ramp.reached_ratio == -0.0125
    assert ramp.closure == pytest.approx(0.4437, abs=5e-5)
    assert FeasibilityCheck().check(scene("loading.amplitude_ratio=-0.015")).closure < CLOSURE_LIMIT


def test_amplitude_past_closure_is_refused_naming_where_the_section_closes():
    """A/H = -0.4 (accepted by the key's range) is refused: the message names the key, its
    value and the A/H at which the dry section closes to 95 % (coarse: -0.02571)."""
    with pytest.raises(InfeasibleScene) as err:
        FeasibilityCheck().check(scene("loading.amplitude_ratio=-0.4"))
    assert isinstance(err.value, SceneError) and err.value.kind == "closed"
    text = str(err.value)
    assert "\n" not in text
    assert "loading.amplitude_ratio = -0.4" in text
    assert f"95 % at A/H = {err.value.limit_ratio:.4g}" in text
    assert err.value.limit_ratio == pytest.approx(-0.02571, abs=1e-5)


def test_named_amplitude_agrees_with_a_ramp_five_times_finer(monkeypatch):
    """Linear interpolation within an increment: the default increments and ones five
    times smaller put the limit within 2e-5 of each other in A/H (measured 8e-6)."""
    s = scene("numerics.mesh=draft")
    coarse = dry_ramp(s, -0.4)
    monkeypatch.setattr(feasibility, "FIRST_STEP", feasibility.FIRST_STEP / 5)
    monkeypatch.setattr(feasibility, "CLOSURE_STEP", feasibility.CLOSURE_STEP / 5)
    fine = dry_ramp(s, -0.4)
    assert fine.increments > 3 * coarse.increments
    assert coarse.limit_ratio == pytest.approx(fine.limit_ratio, abs=2e-5)


def test_named_amplitude_is_where_the_3d_dry_cell_closes():
    """Independent estimate: the 3D dry cell (the coupled run's solid, its own side-wall
    closure) loaded to the named amplitude in two quasi-static steps closes to 95 % there,
    within 1e-3 of closure (measured -3.5e-4, i.e. 8e-6 in A/H: the ramp's interpolation)."""
    from orchestrator.models.solid_cell import SolidCell

    limit = dry_ramp(scene("numerics.mesh=draft"), -0.4).limit_ratio
    s = scene(
        "numerics.mesh=draft", f"loading.amplitude_ratio={limit!r}", "numerics.steps_per_cycle=4"
    )  # steps 1, 2: v = A/2, A
    cell = SolidCell(s, build_meshes(s.geometry, "draft"))
    state = cell.initial_state()
    for k in (1, 2):
        state, _ = cell.solve(state, k * s.time_step)
    closure = cell.side_wall_closure(state.u[cell.meshes.solid_interface_nodes]).value
    assert closure == pytest.approx(CLOSURE_LIMIT, abs=1e-3)


def test_a_section_solve_failure_is_named_with_the_last_amplitude_solved(monkeypatch):
    """A section whose solve fails past |A/H| = 0.004 (a stand-in for a Newton failure)
    is refused as 'cannot be solved' at the first increment past it, naming that and the
    last solved amplitude, which bound the valid range."""
    solve = CrossSectionModel.solve
    height = scene().geometry.cell_height

    def failing(self, start, v, p, *args, **kwargs):
        if abs(v) > 0.004 * height:
            raise SolidFailed(f"section solve at v = {v:.4g} m: no convergence")
        return solve(self, start, v, p, *args, **kwargs)

    monkeypatch.setattr(CrossSectionModel, "solve", failing)
    with pytest.raises(InfeasibleScene) as err:
        FeasibilityCheck().check(scene("numerics.mesh=draft", "loading.amplitude_ratio=-0.01"))
    limit = err.value.limit_ratio
    assert err.value.kind == "failed"
    # the first increment is FIRST_STEP; the next at most STEP_GROWTH times as long
    first = -feasibility.FIRST_STEP
    assert first * (1 + feasibility.STEP_GROWTH) <= limit < -0.004
    text = str(err.value)
    assert "loading.amplitude_ratio = -0.01" in text
    assert f"cannot be solved at A/H = {limit:.4g} (last solved at {first:.4g}" in text
    assert "no convergence" in text and f"valid here: |A/H| <= {-first:.4g}" in text


def test_one_ramp_per_section_answers_every_amplitude(monkeypatch, tmp_path):
    """Ramps are cached by geometry, tube, matrix and mesh level: the 162-point efficiency
    map (one section, six amplitudes) pays one ramp, to its largest |A/H| = 0.015, and a
    second load of it none (the ramp is in the section-table cache); the scaling pair (two
    tube/matrix moduli) two; a changed fluid needs no new ramp."""
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "cache"))
    calls = []

    def counting(s, target):
        calls.append((s.tube.E, s.matrix.G, target))
        return dry_ramp(s, target)

    monkeypatch.setattr(feasibility, "dry_ramp", counting)
    assert len(load_sweep("cases/efficiency_map.toml").points) == 162
    assert calls == [(2e9, 1e7, -0.015)]
    load_sweep("cases/efficiency_map.toml")
    assert len(calls) == 1
    calls.clear()
    load_sweep("cases/scaling_pair.toml")
    assert sorted(calls) == [(1.5e9, 7.5e6, -0.01), (2e9, 1e7, -0.01)]
    calls.clear()
    check = FeasibilityCheck()
    check.prepare([scene("loading.amplitude_ratio=-0.005"), scene("loading.amplitude_ratio=-0.4")])
    check.check(scene("loading.amplitude_ratio=-0.005", "fluid.mu=1.0"))
    with pytest.raises(InfeasibleScene):
        check.check(scene("loading.amplitude_ratio=-0.03"))
    assert calls == [(2e9, 1e7, -0.4)]


def test_a_cached_ramp_is_the_ramp_it_stored(monkeypatch, tmp_path):
    """The cache gives back the computed ramp field for field (floats round-trip exactly
    through JSON), not a second computation."""
    monkeypatch.setenv(CACHE_ENV, str(tmp_path))
    s = scene("numerics.mesh=draft", "loading.amplitude_ratio=-0.4")
    first = feasibility.cached_ramp(s, -0.4)
    monkeypatch.setattr(feasibility, "dry_ramp", lambda *a: pytest.fail("ramped again"))
    assert feasibility.cached_ramp(s, -0.4) == first
    assert first.kind == "closed" and first.limit_ratio == pytest.approx(-0.0253, abs=5e-5)


@pytest.mark.parametrize("fidelity", ["3d", "slice", "auto"])
def test_run_scene_refuses_an_infeasible_scene_before_any_model_runs(tmp_path, fidelity):
    """At every fidelity, A/H = -0.4 is an InfeasibleScene from run_scene, and the run
    directory is not even created."""
    s = scene("numerics.mesh=draft", "loading.amplitude_ratio=-0.4", f"numerics.fidelity={fidelity}")
    with pytest.raises(InfeasibleScene, match=r"A/H = -0\.0253"):
        run_scene(s, tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()


def test_a_sweep_with_an_infeasible_point_is_refused_naming_it(tmp_path):
    """The first infeasible point is named with its grid values, and how many more fail."""
    path = tmp_path / "s.toml"
    path.write_text(
        f'base = "{Path(DEFAULT).resolve()}"\n'
        '[set]\n"numerics.mesh" = "draft"\n'
        '[grid.product]\n"loading.amplitude_ratio" = [-0.01, -0.03, -0.4]\n'
    )
    with pytest.raises(SweepFileError) as err:
        load_sweep(path)
    text = str(err.value)
    assert text.startswith(
        "point p0001 (loading.amplitude_ratio=-0.03): loading.amplitude_ratio = -0.03: the dry cross-section"
    )
    assert "A/H = -0.0253" in text and "(1 more points likewise)" in text


# ------------------------------------------------------------------ error classes
def test_sweep_errors_are_not_scene_errors():
    """A sweep that cannot start (e.g. no Dask scheduler) is no invalid scene; bad sweep
    file content is a SweepFileError, still a SweepError."""
    assert not issubclass(SweepError, SceneError)
    assert issubclass(SweepFileError, SweepError) and not issubclass(SweepFileError, SceneError)


def test_a_participant_failure_outside_the_step_loop_is_a_run_failure(tmp_path, monkeypatch):
    """A SolidFailed raised while a model sets up (not mapped to a status by its driver)
    reaches the caller as RunFailed naming the class and the message, with status
    solid_failed in the exception and in summary.json."""

    def broken(*args, **kwargs):
        raise SolidFailed("section solve at v = -0.0008 m, p = 0 Pa: no convergence after 4 cuts")

    monkeypatch.setattr("orchestrator.models.slice.run_slice", broken)
    s = scene("numerics.mesh=draft", "numerics.fidelity=slice")
    with pytest.raises(RunFailed, match="SolidFailed: section solve at v = -0.0008 m") as err:
        simulate.run_scene(s, tmp_path / "run", progress=False)
    assert err.value.status == "solid_failed"
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["status"] == "solid_failed"
