"""The 3D coupled loop end to end without OpenFOAM.

`CoupledRun` with the finite-strain solid cell and a lumped squeeze-film fluid
(`orchestrator.models.squeeze_film`): every path of the loop (predictor, accelerated
iterations, backtracking, closure staging, checkpoint and resume, every status) in
seconds. The same loop with OpenFOAM is tested in test_fsi.py and test_extremes.py.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from orchestrator.coupling.participants import SolidFailed
from orchestrator.models.driver import CLOSURE_LIMIT, STATUSES, RunFailed
from orchestrator.models.solid_cell import CellSolid, SolidCell
from orchestrator.models.squeeze_film import squeeze_film_run
from orchestrator.outputs.history import read_history
from orchestrator.problem.mesh import build_meshes
from orchestrator.problem.scene import load_scene

ROOT = Path(__file__).resolve().parents[1]
#: The draft cell at 6 steps per cycle: the loop's paths, not accurate numbers; trilinear
#: elements, whose solves are 6x cheaper (the loop does not depend on the element; the
#: default quadratic one has its own balance test below).
TRILINEAR = ["numerics.tube_element=hex1", "numerics.matrix_element=hex1"]
BASE = ["numerics.mesh=draft", "numerics.vtu_interval=0", "numerics.steps_per_cycle=6", *TRILINEAR]


def scene(*overrides: str):
    return load_scene(ROOT / "cases" / "default.toml", BASE + list(overrides))


def summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    """1.5 cycles (9 steps), uninterrupted."""
    s = scene("numerics.cycles=1.5")
    out = tmp_path_factory.mktemp("straight")
    return s, out, squeeze_film_run(s, out).run(progress=False)


def test_a_full_run_finishes_with_its_energy_and_mass_balanced(straight):
    """Over the steady cycle the boundary work goes into stored energy and the fluid
    (measured balance error 8.5e-6 at 8 steps per cycle, 1.7e-5 for the slice model's
    own balance): within 5e-5 of the work put in. Every step the fluid's outflow equals the
    rate at which the solid's cavity (the solid's own volume integral) loses volume,
    within 2e-3 of the largest outflow: the two see the same wall only up to the coupling
    tolerance (1e-4 on the displacement, on walls whose motion is ~1e-2 of their position)
    and the fluid's quad midpoint rule. summary.json reports that figure."""
    s, out, result = straight
    assert result.summary["status"] == "finished" and result.summary["model"] == "3d"
    assert 0.0 < result.summary["efficiency"] < 1.0
    assert abs(result.summary["energy_balance_error"]) < 5e-5
    h = read_history(out / "history.csv")
    assert h["step"].tolist() == list(range(s.n_steps + 1))
    loss = -np.diff(h["cavity_volume"]) / s.time_step
    q = h["exit_flow_rate"][1:]
    assert np.max(np.abs(q - loss)) < 2e-3 * np.abs(q).max()
    # the summary reports it, in the squeeze film's own (backward Euler) differences
    assert result.summary["flow_balance_error"] == pytest.approx(
        np.max(np.abs(q - loss)) / np.abs(q).max(), rel=1e-12
    )
    assert 1.0 < result.summary["mean_coupling_iterations"] <= 6.0


def test_the_default_quadratic_solid_keeps_mass_and_energy_balanced(tmp_path):
    """The same run with the default triquadratic elements (27-node hexes): the fluid's face
    forces enter through the faces' own shape functions and its work is counted on the
    solid's nodes, so the energy balance stays within 5e-5 (measured 1.1e-5). The fluid sees
    the wall only at the solid's vertices and mid-nodes along z, the solid's cavity is
    bounded by its faces curved in the section: outflow and the solid cavity's volume rate
    differ by at most 5e-3 of the largest outflow (the issue's bound; measured 3.9e-3 on
    the ungraded draft cell; the graded coarse default: slow test below)."""
    s = load_scene(ROOT / "cases" / "default.toml", BASE[:3] + ["numerics.cycles=1.5"])
    assert s.numerics.tube_element == s.numerics.matrix_element == "hex2"
    result = squeeze_film_run(s, tmp_path).run(progress=False)
    assert result.summary["status"] == "finished"
    assert abs(result.summary["energy_balance_error"]) < 5e-5
    assert _mass_balance(s, tmp_path) < 5e-3


def _mass_balance(s, out: Path) -> float:
    """Largest |exit flow - the solid cavity's volume loss rate| / the largest exit flow."""
    h = read_history(out / "history.csv")
    loss = -np.diff(h["cavity_volume"]) / s.time_step
    q = h["exit_flow_rate"][1:]
    return float(np.max(np.abs(q - loss)) / np.abs(q).max())


@pytest.mark.slow
def test_the_default_coarse_cell_keeps_the_mass_balance_within_half_a_percent(tmp_path):
    """The default elements on the default (coarse) cell, the first half cycle at 6 steps per
    cycle (the peak flow): outflow and the solid cavity's volume rate agree within 5e-3 of
    the peak (the issue's bound; measured 3.6e-3, 90 s: the side-wall cells, graded towards
    the corner, are longest at y = 0, where the wall bends most; 1.7e-3 ungraded)."""
    s = load_scene(
        ROOT / "cases" / "default.toml",
        ["numerics.vtu_interval=0", "numerics.steps_per_cycle=6", "numerics.cycles=0.5"],
    )
    assert s.numerics.mesh == "coarse" and s.numerics.tube_element == "hex2"
    assert squeeze_film_run(s, tmp_path).run(progress=False).summary["status"] == "finished"
    assert _mass_balance(s, tmp_path) < 5e-3


def test_a_killed_run_resumes_to_the_uninterrupted_history(straight, tmp_path):
    """kill -9 mid-run (checked: the process died of the signal with some, not all, steps
    on disk), then --resume: the history equals the straight run's with the same coupling
    iterations per step (the checkpoint holds the solid state, the fluid's accepted volume,
    the predictor's history and the IQN-ILS columns; the solid's modified Newton reuses a
    factorization only within a step, so the resumed steps repeat the straight run's
    solves): equal to 1e-13 relative (round-off). The summary's wall time covers both
    sessions."""
    s, ref, _ = straight
    code = (
        "import sys; from orchestrator.problem.scene import load_scene; "
        "from orchestrator.models.squeeze_film import squeeze_film_run; "
        f"s = load_scene({str(ROOT / 'cases' / 'default.toml')!r}, {BASE + ['numerics.cycles=1.5']!r}); "
        f"squeeze_film_run(s, {str(tmp_path)!r}).run(progress=False)"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", code], cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)}
    )
    history = tmp_path / "history.csv"
    deadline = time.monotonic() + 300
    rows = 0
    while time.monotonic() < deadline and proc.poll() is None:
        rows = len(history.read_text().splitlines()) - 1 if history.exists() else 0
        if rows >= 4:  # steps 0..3 on disk
            os.kill(proc.pid, signal.SIGKILL)
            break
        time.sleep(0.05)
    proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL, "the run was not interrupted"
    done = len(read_history(history)["step"])
    assert 4 <= done < s.n_steps + 1
    result = squeeze_film_run(s, tmp_path, resume=True).run(progress=False)
    a, b = read_history(ref / "history.csv"), read_history(history)
    assert b["step"].tolist() == a["step"].tolist()
    assert b["coupling_iterations"].tolist() == a["coupling_iterations"].tolist()
    for key in ("stress_avg", "p_center", "cavity_volume", "fluid_work"):
        np.testing.assert_allclose(b[key], a[key], rtol=1e-13, atol=0)
    assert result.summary["efficiency"] == pytest.approx(straight[2].summary["efficiency"], rel=1e-13)
    # the summary's time is the whole run's, the steps before the kill included
    assert result.summary["wall_time_s"] >= float(np.sum(b["wall_time_s"][1:]))
    assert 0 < result.summary["time_split_s"]["other"] < result.summary["wall_time_s"]


def test_a_fluid_failing_on_the_predictor_stops_as_fluid_failed(tmp_path):
    """The fluid cannot run step 2's first iterate (nothing to back off to): status
    fluid_failed naming the step and the fluid's reason; the finished rows stay."""
    s = scene("numerics.cycles=0.5")

    def fail(step, iteration, wall):
        return "cells inverted" if (step, iteration) == (2, 0) else None

    with pytest.raises(RunFailed, match="fluid solver failed in step 2: .*cells inverted") as err:
        squeeze_film_run(s, tmp_path, fail=fail).run(progress=False)
    assert "finished steps:" in str(err.value) and "summary:" in str(err.value)
    out = summary(tmp_path)
    assert out["status"] == "fluid_failed" and out["steps"] == 1
    assert read_history(tmp_path / "history.csv")["step"].tolist() == [0, 1]


def test_an_iterate_the_fluid_cannot_run_is_halved_back_and_the_step_converges(straight, tmp_path):
    """Step 1's second iterate (an accelerated estimate) is refused by the fluid: the loop
    halves it towards the predictor, goes on and converges to the same step as the
    undisturbed run (both within the relative coupling tolerance 1e-4: the top stress
    agrees to 1e-3)."""
    s = scene("numerics.cycles=0.5")
    seen = []

    def fail(step, iteration, wall):
        seen.append((step, iteration))
        return "pressure solver stalled" if (step, iteration) == (1, 1) else None

    result = squeeze_film_run(s, tmp_path, fail=fail).run(progress=False)
    assert result.summary["status"] == "finished"
    assert (1, 2) in seen  # the halved iterate was evaluated after the refusal
    a, b = read_history(straight[1] / "history.csv"), read_history(tmp_path / "history.csv")
    np.testing.assert_allclose(b["stress_avg"][1:], a["stress_avg"][1 : len(b["step"])], rtol=1e-3)


class _FailingSolid(CellSolid):
    """The solid cell, whose Newton 'fails' on the first solve of one step."""

    def __init__(self, cell, fail_step):
        super().__init__(cell)
        self.fail_step, self.calls = fail_step, 0

    def step(self, t_next, loads):
        step = round(t_next / self.cell.scene.time_step)
        if step == self.fail_step and self.calls == 0:
            self.calls += 1
            raise SolidFailed(f"solid Newton failed at t = {t_next:.6g} s: no convergence after 4 cuts")
        return super().step(t_next, loads)


def test_a_solid_failing_on_the_predictor_stops_as_solid_failed(tmp_path):
    s = scene("numerics.cycles=0.5")
    solid = _FailingSolid(SolidCell(s, build_meshes(s.geometry, "draft")), fail_step=2)
    with pytest.raises(RunFailed, match="solid solver failed in step 2: solid Newton failed"):
        squeeze_film_run(s, tmp_path, solid=solid).run(progress=False)
    assert summary(tmp_path)["status"] == "solid_failed"
    assert read_history(tmp_path / "history.csv")["step"].tolist() == [0, 1]


def test_a_coupling_that_does_not_converge_stops_as_diverged(tmp_path):
    """One iteration allowed per step: step 1 cannot converge from its predictor (the
    previous, undeformed wall); status diverged, with the residual history."""
    s = scene("numerics.cycles=0.5", "coupling.max_iterations=1")
    with pytest.raises(RunFailed, match=r"coupling failed in step 1 .*no convergence.*residuals"):
        squeeze_film_run(s, tmp_path).run(progress=False)
    assert summary(tmp_path)["status"] == "diverged"


def test_closing_side_walls_stop_as_closed_before_the_fluid_sees_the_limit(tmp_path):
    """A/H = -0.03 (2.4 times the reference amplitude): the coupling's estimates of step 3
    (omega t = 3 pi / 4) close the exit's side walls past the limit (measured 115 %) three
    iterations in a row. Status closed, where (the exit) and when (step 3) in the message
    and in closed_at; no wall at or past the limit was handed to the fluid; every
    accepted step is below it."""
    s = scene("numerics.steps_per_cycle=8", "numerics.cycles=0.5", "loading.amplitude_ratio=-0.03")
    run = squeeze_film_run(s, tmp_path)
    sent = []
    fluid_step = run.fluid.step

    def watched(t_n, dt, wall):
        sent.append(run.solid.side_wall_closure(wall).value)
        return fluid_step(t_n, dt, wall)

    run.fluid.step = watched
    with pytest.raises(
        RunFailed,
        match=r"cavity side walls at the exit \(z = 10 mm, y = 0 mm\) "
        r"reach 95 % closure at omega t = 2\.356 rad \(step 3",
    ):
        run.run(progress=False)
    assert max(sent) < CLOSURE_LIMIT
    out = summary(tmp_path)
    assert out["status"] == "closed" and out["status"] in STATUSES
    at = out["closed_at"]
    assert at["stage"] == "coupling" and at["step"] == 3
    assert at["z"] == pytest.approx(s.geometry.tube_half_length)
    assert out["closure_max"] < CLOSURE_LIMIT and out["steps"] == 2


def test_the_predictor_drops_its_order_rather_than_extrapolate_past_the_limit(tmp_path):
    """Accepted side walls at 0, 40 and 80 % closure extrapolate quadratically (and
    linearly) to 120 %: the predictor falls back to the last accepted wall (order 0).
    A last accepted wall at the limit itself stops the step as closed (stage predictor)."""
    from orchestrator.models.driver import CavityClosed

    s = scene("numerics.cycles=0.5")
    run = squeeze_film_run(s, tmp_path)
    side = run.solid.cell.side_wall
    x0 = run.solid.cell._side_x0[:, 0]

    def wall(closure):
        u = np.zeros((len(run.solid.nodes), 3))
        u[side, 0] = -closure * x0
        return u

    run.previous = [wall(0.0), wall(0.4), wall(0.8)]
    np.testing.assert_array_equal(run._predictor(), wall(0.8).ravel())
    run.previous = [wall(0.1), wall(0.2), wall(0.3)]
    np.testing.assert_allclose(run._predictor(), wall(0.4).ravel(), rtol=1e-12)  # quadratic = linear here
    run.previous = [wall(0.9), wall(0.96)]
    with pytest.raises(CavityClosed) as err:
        run._predictor()
    assert err.value.details["stage"] == "predictor" and err.value.status == "closed"


def test_a_checkpoint_of_another_model_or_format_is_refused_not_misread(straight, tmp_path):
    """Resuming a 3D run from a slice model's checkpoint (or from one of another format)
    stops with a CheckpointError naming the file and what it holds."""
    import shutil

    from orchestrator.outputs.checkpoint import CheckpointError, load_checkpoint, save_checkpoint

    s, ref, _ = straight
    shutil.copytree(ref, tmp_path / "run")
    arrays, meta = load_checkpoint(tmp_path / "run", "3d")
    meta = {k: v for k, v in meta.items() if k not in ("format", "model")}
    save_checkpoint(tmp_path / "run", "slice", arrays, meta)
    from orchestrator.outputs.checkpoint import CHECKPOINT_FORMAT

    with pytest.raises(
        CheckpointError, match=rf"state\.npz is a checkpoint of format {CHECKPOINT_FORMAT} of a 'slice' run"
    ):
        squeeze_film_run(s, tmp_path / "run", resume=True)


def test_the_squeeze_film_fluid_is_lubrication_theory_on_the_wall():
    """The fake fluid against closed forms (slot cavity, half gap a, half height h): its
    quarter cavity volume is a h L at rest and (1 - c) a h L after u = (-c x, 0, 0), to
    round-off (the wall quads stay rectangles); its wall forces integrate
    p(z) = R' q (L^2 - z^2) / 2 to F_x = R' q L^3 h / 3 and F_y = R' q L^3 a (1 - c) / 3
    (the midpoint rule in z: measured 1.4e-3 on draft, 2.4e-4 on coarse; observed order 2)."""
    from foam_case.analytic import duct_resistance
    from orchestrator.models.squeeze_film import SqueezeFilmFluid

    errors = {}
    for level in ("draft", "coarse"):
        s = scene(f"numerics.mesh={level}")
        m = build_meshes(s.geometry, level)
        fluid, sec, L = SqueezeFilmFluid(s, m), m.section, s.geometry.tube_half_length
        a, h = sec.half_gap, sec.cavity_half_height
        assert fluid.volume == pytest.approx(a * h * L, rel=1e-12)
        c, dt = 1e-3, 1e-3
        u = np.zeros((len(m.solid_interface_nodes), 3))
        u[:, 0] = -c * m.solid.points[m.solid_interface_nodes, 0]
        forces = fluid.step(0.0, dt, u).forces.sum(axis=0)
        assert fluid.cavity_volume(u) == pytest.approx((1 - c) * a * h * L, rel=1e-12)
        rq = duct_resistance(a, h, s.fluid.mu) * c * a * h / dt
        errors[level] = (forces[0] / (rq * L**3 * h / 3) - 1, forces[1] / (rq * L**3 * a * (1 - c) / 3) - 1)
    assert 0 < errors["draft"][0] < 2e-3 and 0 < errors["coarse"][0] < 4e-4
    assert 0 < errors["draft"][1] < 2e-3 and 0 < errors["coarse"][1] < 4e-4
    order = np.log(errors["draft"][0] / errors["coarse"][0]) / np.log(28 / 12)
    assert 1.7 < order < 2.3
