"""The coupled run end to end on the draft mesh: balances, resume after kill -9, failures.

A quarter cycle at 24 steps per cycle (6 steps, the loading ramp from rest) keeps these runs
to seconds; the balances below hold step by step, not only over a cycle.
"""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from orchestrator.models.driver import RunFailed
from orchestrator.models.fsi import openfoam_run
from orchestrator.outputs.history import read_history
from orchestrator.outputs.layout import HISTORY_FILE
from orchestrator.problem.scene import load_scene
from orchestrator.problem.time_schemes import history_rates

pytestmark = pytest.mark.openfoam

SETTINGS = [
    # trilinear elements: these test the coupling with OpenFOAM (6x cheaper solves); the
    # default quadratic solid with OpenFOAM: test_fsi.py::test_the_default_quadratic_solid_*
    "numerics.tube_element=hex1",
    "numerics.matrix_element=hex1",
    "numerics.mesh=draft",
    "numerics.steps_per_cycle=24",
    "numerics.cycles=0.25",
    "numerics.vtu_interval=2",
]


#: Exit flow against the solid cavity's volume rate, share of the peak flow. The floor is
#: the fluid's pressure solves to 5 % of their initial residual, not the coupling:
#: measured (largest over the 6 steps) 5.0e-5 to 5.2e-5 whichever state the solid's Newton
#: starts from, up to 8.1e-5 along another coupling path, 5.1e-5 / 5.2e-5 at coupling
#: tolerances 1e-5 / 1e-6, 5.5e-5 with the outer loops to 1e-7, 2.6e-5 with exact pressure
#: solves; BDF2 3.5e-5. The issue's bound is 5e-3.
MASS_BALANCE = 1.5e-4


def scene(*extra):
    return load_scene("cases/default.toml", SETTINGS + list(extra))


def read(out):
    return read_history(out / HISTORY_FILE)


@pytest.fixture(scope="module")
def reference_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("fsi")
    openfoam_run(scene(), out).run(progress=False)
    return out


def test_mass_balance_exit_flow_equals_cavity_volume_loss(reference_run):
    """Incompressible fluid: exit flow rate at t_n+1 = minus the cavity's volume rate in the
    time scheme's differences (BDF2, the default) within MASS_BALANCE of the peak flow rate,
    every step; summary.json reports that figure."""
    h = read(reference_run)
    s = scene()
    loss = -history_rates(s.numerics.time_scheme, h["cavity_volume"], s.time_step)
    q = h["exit_flow_rate"][1:]
    assert np.all(q > 0)
    assert np.max(np.abs(q - loss)) < MASS_BALANCE * q.max()
    summary = json.loads((reference_run / "summary.json").read_text())
    assert summary["flow_balance_error"] == pytest.approx(np.max(np.abs(q - loss)) / q.max(), rel=1e-12)


def test_second_order_time_keeps_the_mass_balance_in_its_own_differences(tmp_path):
    """``numerics.time_scheme = "bdf2"``: OpenFOAM's backward scheme moves the mesh with
    BDF2 fluxes, so the exit flow equals the BDF2 rate of the cavity volume (its first step
    backward Euler), within MASS_BALANCE of the peak flow as with Euler; the Euler difference
    of the same volumes misses it by more than 2 %."""
    s = scene("numerics.time_scheme=bdf2")
    openfoam_run(s, tmp_path).run(progress=False)
    h = read(tmp_path)
    q = h["exit_flow_rate"][1:]
    loss = -history_rates("bdf2", h["cavity_volume"], s.time_step)
    assert np.max(np.abs(q - loss)) < MASS_BALANCE * q.max()
    euler = -history_rates("euler", h["cavity_volume"], s.time_step)
    assert np.max(np.abs(q - euler)) > 2e-2 * q.max()


@pytest.mark.parametrize("tube", ["hex2", "hexs2"], ids=["default", "hexs2_tube"])
def test_the_default_quadratic_solid_keeps_the_balances_with_openfoam(tmp_path, tube):
    """Default triquadratic elements (27-node hexes) on the draft cell, 6 steps, and a 20-node
    tube in them: OpenFOAM's face forces enter through the faces' shape functions and the
    fluid's work is counted on the solid's nodes, so top work = strain energy + fluid work
    within 5e-5 (measured 2.2e-5, hexs2 tube 2.2e-5). The fluid follows the wall's vertices and
    mid-nodes along z, the solid's cavity is bounded by its faces curved in the section: exit
    flow and the solid cavity's volume rate agree within 5e-3 of the peak flow every step (the
    issue's bound; measured 3.4-3.5e-3 with BDF2 for both tubes, 3.3e-3 with backward Euler)."""
    s = load_scene("cases/default.toml", [*SETTINGS[2:], f"numerics.tube_element={tube}"])
    assert s.numerics.matrix_element == "hex2"
    openfoam_run(s, tmp_path).run(progress=False)
    h = read(tmp_path)
    loss = -history_rates(s.numerics.time_scheme, h["cavity_volume"], s.time_step)
    q = h["exit_flow_rate"][1:]
    assert np.max(np.abs(q - loss)) < 5e-3 * q.max()
    g = s.geometry
    volume = g.cell_width * g.cell_height * g.tube_half_length / 4
    w_top = volume * np.sum(0.5 * (h["stress_avg"][1:] + h["stress_avg"][:-1]) * np.diff(h["strain"]))
    assert h["strain_energy"][-1] + h["fluid_work"][-1] == pytest.approx(w_top, rel=5e-5)


def test_energy_balance_boundary_work_is_stored_or_given_to_the_fluid(reference_run):
    """Quasi-static hyperelastic solid: top-boundary work = strain energy + work on the
    fluid (both sides by the trapezoidal rule), within 5e-5 of the work (measured 6.7e-6,
    with the fluid taking 31 % of it; 7x margin)."""
    h = read(reference_run)
    s = scene()
    g = s.geometry
    volume = g.cell_width * g.cell_height * g.tube_half_length / 4
    w_top = volume * np.sum(0.5 * (h["stress_avg"][1:] + h["stress_avg"][:-1]) * np.diff(h["strain"]))
    stored = h["strain_energy"][-1]
    assert h["fluid_work"][-1] > 0.1 * w_top
    assert stored + h["fluid_work"][-1] == pytest.approx(w_top, rel=5e-5)


def test_the_coupling_tolerance_bounds_the_error_against_a_tightly_converged_run(reference_run, tmp_path):
    """The stopping test means what it says: the default run (|r| <= 1e-4 |x|) agrees with
    the same run converged to 1e-7 (its error then ~1e-3 of the default's) within the
    coupling tolerance 1e-4 of each peak: stress, centre pressure, cavity volume, fluid
    work (measured: 3.6e-6, 1.3e-5, 6.5e-8, 3.8e-6). IQN-ILS needs at most 10 iterations
    per step (measured 5-6; 6-8 at 1e-7). Backward Euler: with BDF2 the residual stalls at
    0.7-3.6e-6 (measured in step 3 over 100 iterations), so 1e-7 cannot be a reference."""
    euler = "numerics.time_scheme=euler"
    openfoam_run(scene(euler), tmp_path / "default").run(progress=False)
    tight = scene(euler, "coupling.tolerance=1e-7", "coupling.max_iterations=100")
    openfoam_run(tight, tmp_path / "tight").run(progress=False)
    _agree(tmp_path / "default", tmp_path / "tight", 1e-4)
    its = read(reference_run)["coupling_iterations"][1:]
    assert np.all((its >= 1) & (its <= 10)), its


def test_a_killed_run_resumes_to_the_same_results(reference_run, tmp_path):
    """kill -9 in the middle (after step 2 of 6 is written, while the run is still going:
    checked, the test fails if the run ended or never got there), then --resume: every
    step once, values equal to the uninterrupted run (1e-6 of each column's peak; measured
    1.1e-7 at most: the resumed steps converge to the coupling tolerance from another start)."""
    out = tmp_path / "killed"
    cmd = [
        sys.executable,
        "-m",
        "orchestrator.workflows.cli",
        "run",
        "cases/default.toml",
        "--out",
        str(out),
        "--quiet",
    ] + [a for kv in SETTINGS for a in ("--set", kv)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    path, written = out / HISTORY_FILE, 0
    deadline = time.monotonic() + 600
    while proc.poll() is None and time.monotonic() < deadline:
        written = len(path.read_text().splitlines()) - 1 if path.exists() else 0
        if written >= 3:  # steps 0..2
            break
        time.sleep(0.05)
    running = proc.poll() is None
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert running, f"the run ended (exit {proc.returncode}) before it could be killed"
    assert written >= 3, "step 2 not written within 600 s: the run was never interrupted mid-run"
    written = len(path.read_text().splitlines()) - 1
    assert 3 <= written < 7, f"{written} rows at the kill: not in the middle of the 6 steps"
    done = subprocess.run(cmd + ["--resume"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    a, b = read(reference_run), read(out)
    np.testing.assert_array_equal(b["step"], np.arange(7))
    pvd = (out / "solid.pvd").read_text()
    assert [pvd.count(f"step_{k:05d}.vtu") for k in range(7)] == [1, 0, 1, 0, 1, 0, 1]
    for key in ("stress_avg", "p_center", "cavity_volume", "exit_flow_rate", "fluid_work"):
        scale = np.nanmax(np.abs(a[key]))
        np.testing.assert_allclose(b[key], a[key], rtol=0, atol=1e-6 * scale, err_msg=key)


def test_divergence_stops_with_history_and_keeps_finished_steps(tmp_path):
    """Plain Picard (relaxation 1) needs 6-12 iterations per step here (measured); capped at
    3 it does not converge in step 1: the run stops with the residual history and where the
    logs are; the finished rows and summary.json remain."""
    s = scene("coupling.method=constant", "coupling.relaxation=1.0", "coupling.max_iterations=3")
    with pytest.raises(RunFailed) as err:
        openfoam_run(s, tmp_path).run(progress=False)
    msg = str(err.value)
    assert "coupling failed in step 1" in msg and "relative residuals per iteration" in msg
    assert "logs:" in msg
    assert (tmp_path / "summary.json").exists()
    assert read(tmp_path)["step"].tolist() == [0.0]


def test_vanishing_viscosity_gives_the_dry_cell(tmp_path):
    """omega*mu -> 0 (omega = 2 pi rad/s, mu = 1e-4 Pa s: omega mu = 2e-4 pi Pa, Re = 0.3).
    The viscous load scales with omega*mu: at 2.2e-6 of the default scene's omega*mu (where
    the fluid carries about half the peak stress) it is ~1e-6 of the peak. So the stress
    follows the dry cell's within 3e-6 of its peak and Sigma < 1e-5 (the elastic limit,
    Sigma = 0): a few times that estimate and the measured 6.4e-7 and 1.7e-6."""
    from orchestrator.models.dry import run_dry_cell
    from orchestrator.outputs.summary import cycle_figures

    extra = [
        "loading.omega=6.283185307179586",
        "fluid.mu=1e-4",
        "numerics.steps_per_cycle=16",
        "numerics.cycles=1.5",
    ]
    s = scene(*extra)
    openfoam_run(s, tmp_path / "wet").run(progress=False)
    run_dry_cell(s, tmp_path / "dry", progress=False)
    wet, dry = read(tmp_path / "wet"), read(tmp_path / "dry")
    peak = np.abs(dry["stress_avg"]).max()
    assert np.max(np.abs(wet["stress_avg"] - dry["stress_avg"])) < 3e-6 * peak
    assert abs(cycle_figures(s, wet)["efficiency"]) < 1e-5


def _agree(out, reference, tol):
    a, b = read(out), read(reference)
    for key in ("stress_avg", "p_center", "cavity_volume", "fluid_work"):
        rel = np.nanmax(np.abs(a[key] - b[key])) / np.nanmax(np.abs(b[key]))
        assert rel < tol, (key, rel)


def test_aitken_and_iqn_ils_agree_within_the_coupling_tolerance(reference_run, tmp_path):
    """Both converge to |r| <= 1e-4 |x|: stress, centre pressure, cavity volume and fluid
    work agree to 1e-4 of their peaks (measured: 2e-5, 5e-5, 4e-7, 7e-6); Aitken needs
    more iterations."""
    openfoam_run(scene("coupling.method=aitken"), tmp_path).run(progress=False)
    _agree(tmp_path, reference_run, 1e-4)
    assert (
        read(tmp_path)["coupling_iterations"][1:].mean()
        > read(reference_run)["coupling_iterations"][1:].mean()
    )


def test_constant_relaxation_agrees_too(reference_run, tmp_path):
    """Constant relaxation 0.5 (11-16 iterations per step here, measured) converges to the
    same result within 1e-4."""
    openfoam_run(
        scene("coupling.method=constant", "coupling.relaxation=0.5", "coupling.max_iterations=100"), tmp_path
    ).run(progress=False)
    _agree(tmp_path, reference_run, 1e-4)


def test_energy_balance_over_the_steady_cycle(tmp_path):
    """1.5 cycles at 24 steps per cycle: the loop area equals the work given to the fluid
    (its viscous dissipation; kinetic energy is negligible at Re ~ 1e-3) plus the change of
    stored energy within 1e-4 of the energy input (measured 1.7e-5; 6x margin); 0 < Sigma < 1."""
    from orchestrator.outputs.summary import cycle_figures

    s = scene("numerics.cycles=1.5")
    openfoam_run(s, tmp_path).run(progress=False)
    fig = cycle_figures(s, read(tmp_path))
    assert abs(fig["energy_balance_error"]) < 1e-4
    assert 0.0 < fig["efficiency"] < 1.0
    assert (tmp_path / "hysteresis.png").stat().st_size > 0


def test_stiff_tube_reduces_to_lubrication_squeeze_flow(tmp_path):
    """Tube 1000x stiffer (E = 2e12 Pa) and A/H = -1e-4: the wall moves as the solid's
    kinematics dictate (the fluid cannot push it back) and the cavity barely changes shape,
    so the centre pressure is lubrication theory's p(z) = R' q (L^2 - z^2)/2, with R' the
    exact duct resistance of the undeformed slot and q the area loss rate (exit flow / L),
    within 3 % every step (the fluid issue's squeeze tolerance; measured -1.3 .. -1.8 %, the
    draft mesh's 5 cells across the half gap make the flow ~2 % easy)."""
    from foam_case.analytic import squeeze_centre_pressure

    s = scene("tube.E=2e12", "loading.amplitude_ratio=-1e-4")
    run = openfoam_run(s, tmp_path)
    run.run(progress=False)
    h = read(tmp_path)
    sec, length = run.solid.cell.meshes.section, s.geometry.tube_half_length
    centres = run.fluid.runner.case.mesh.cell_centres()
    z_probe = centres[np.argmin(np.linalg.norm(centres, axis=1)), 2]  # where p_center is read
    q = h["exit_flow_rate"][1:] / length
    theory = np.array(
        [squeeze_centre_pressure(sec.half_gap, sec.cavity_half_height, s.fluid.mu, qk, length) for qk in q]
    ) * (1 - (z_probe / length) ** 2)
    np.testing.assert_allclose(h["p_center"][1:], theory, rtol=0.03)
