"""The slice model: plane-strain sections, duct conductance, 1D lubrication flow, the run.

References: the rectangular-duct series (White, eq. 3-48) for the conductance; the 3D
solid on the same cross-section mesh for the section (a prismatic cell with u_z = 0 at
both ends and loads uniform in z is exactly in plane strain); the lubrication squeeze
solution p(z) = mu q (L^2 - z^2) / (2 k) for the flow; energy and mass balances for the run.
"""

import json
import logging
import math

import numpy as np
import pytest

from foam_case.analytic import duct_resistance
from orchestrator.models import slice as slice_model
from orchestrator.models.driver import RUN_COLUMNS, RunFailed
from orchestrator.models.dry import run_dry_cell
from orchestrator.models.slice import (
    FIELDS,
    CrossSectionModel,
    SectionTable,
    SliceRun,
    Stations,
    flow_step,
    run_slice,
)
from orchestrator.outputs.checkpoint import load_checkpoint
from orchestrator.outputs.history import read_history
from orchestrator.outputs.layout import HISTORY_FILE
from orchestrator.problem.mesh import build_section_meshes
from orchestrator.problem.scene import SceneError, load_scene
from orchestrator.problem.time_schemes import history_rates

#: The slice model's mechanics with trilinear sections (4x cheaper); the default 27-node
#: sections run in test_errors.py (the dry ramp) and test_fidelity.py.
SLICE = ["numerics.fidelity=slice", "numerics.tube_element=hex1", "numerics.matrix_element=hex1"]


def scene(*extra):
    return load_scene("cases/default.toml", SLICE + list(extra))


@pytest.fixture(scope="module")
def section():
    s = scene()
    return CrossSectionModel(s, build_section_meshes(s.geometry, "coarse"))


def test_rest_conductance_matches_the_duct_series_and_converges():
    """Undeformed 0.1 x 1.5 mm slot, quarter section: k = mu / R'_quarter within 1 % on the
    coarse section, 0.4 % on the medium one; the error falls by > 1.7x per level (Q1: h^2)."""
    s = scene()
    exact = 1.0 / duct_resistance(0.05e-3, 0.75e-3, 1.0)
    errors = []
    for level in ("coarse", "medium", "fine"):
        sec = CrossSectionModel(s, build_section_meshes(s.geometry, level))
        k, _ = sec.duct(np.zeros((len(sec._wall_cav), 2)))
        errors.append(abs(k / exact - 1))
    assert errors[0] < 0.01 and errors[1] < 0.004, errors
    assert errors[0] / errors[1] > 1.7 and errors[1] / errors[2] > 1.7, errors


def test_deformed_conductance_follows_the_wall(section):
    """An affine wall motion x -> 0.6 x, y -> 0.9 y makes a 0.06 x 1.35 mm slot: k within 1.5 %
    of its duct series (the interior follows by harmonic extension)."""
    wall = section._cav_points[section._wall_cav]
    k, phi_axis = section.duct(wall * np.array([0.6 - 1.0, 0.9 - 1.0]))
    exact = 1.0 / duct_resistance(0.6 * 0.05e-3, 0.9 * 0.75e-3, 1.0)
    assert k == pytest.approx(exact, rel=0.015)
    # far from the ends the slot flow is plane Poiseuille: phi on the axis = a^2 / 2
    assert phi_axis == pytest.approx(0.5 * (0.6 * 0.05e-3) ** 2, rel=0.002)


def test_duct_problem_is_scikit_fems_assembly(section):
    """The vectorised duct problem on a deformed cavity (the affine motion above plus a
    random 1 um wall motion) equals scikit-fem's Q1 Laplace and unit-load assembly with the
    wall condensed: conductance and phi to 1e-13 (measured 6e-16 and 4e-15)."""
    import skfem
    from skfem.models.poisson import laplace, unit_load

    wall = section._cav_points[section._wall_cav]
    motion = wall * np.array([0.6 - 1.0, 0.9 - 1.0]) + np.random.default_rng(0).normal(size=wall.shape) * 1e-6
    k, phi_axis = section.duct(motion)
    disp = np.zeros_like(section._cav_points)
    disp[section._wall_cav] = motion
    for c, (free, lu, coupling) in enumerate(section._extension):
        disp[free, c] = lu.solve(-(coupling @ motion[:, c]))
    mesh = skfem.MeshQuad((section._cav_points + disp).T.copy(), section._cav_quads.T.copy())
    basis = skfem.Basis(mesh, skfem.ElementQuad1(), intorder=3)
    A, b = laplace.assemble(basis), unit_load.assemble(basis)
    phi = skfem.solve(*skfem.condense(A, b, D=section._wall_cav))
    assert k == pytest.approx(b @ phi, rel=1e-13)
    assert phi_axis == pytest.approx(phi[section._axis], rel=1e-13)


def test_axial_derivatives_are_those_of_nonlinear_solves(section):
    """The table's d/d eps at peak compression under G/4 (central differences of the
    section values along the tangent response, one linear solve) equal central differences
    of nonlinear solves at eps = +-1e-6 to 1e-8 (measured 7e-10 at most, the top force's;
    at +-1e-5 the nonlinear differences are 1.4e-7 off, their h^2 error. The forward
    difference at 1e-4, the table's until version 6, was 2e-5 to 2e-3 off)."""
    s = scene()
    v, p, h = s.amplitude, 0.25 * s.matrix.G, 1e-6
    sec = section.solve(section.solve(section.initial_state(), v, 0.0).state, v, p, 0.0)
    d = section.axial_derivatives(sec, p)
    plus, minus = (section.solve(sec.state, v, p, p, eps=e).values for e in (h, -h))
    for name in slice_model.AXIAL_FIELDS:
        assert d[name] == pytest.approx((plus[name] - minus[name]) / (2 * h), rel=1e-8), name


def test_section_equals_the_3d_dry_cell(section, tmp_path):
    """Prismatic cell, u_z = 0 at both ends, no fluid: the 3D solution is plane strain, so the
    3D dry cell's top force and cavity volume are the section's per-length values x L_T
    (same elements): within 1e-8 at the first loading steps (both are Newton solutions;
    measured 3.1e-9 at most)."""
    s = scene(
        "numerics.mesh=coarse",
        "numerics.steps_per_cycle=12",
        "numerics.cycles=0.25",
        "numerics.vtu_interval=0",
    )
    run_dry_cell(s, tmp_path, progress=False)
    h = read_history(tmp_path / HISTORY_FILE)
    L, area_top = s.geometry.tube_half_length, 0.5 * s.geometry.cell_width * s.geometry.tube_half_length
    state = section.initial_state()
    for v, stress, volume in zip(h["top_displacement"][1:], h["stress_avg"][1:], h["cavity_volume"][1:]):
        sec = section.solve(state, v, 0.0)
        state = sec.state
        assert sec.values["force"] * L / area_top == pytest.approx(stress, rel=1e-8)
        assert sec.values["area"] * L == pytest.approx(volume, rel=1e-8)


def test_pressure_opens_the_cavity_and_pushes_the_top(section):
    """A cavity pressure increases the cavity area and the (compressive) top force; the
    responses are symmetric in +-p to 1e-5 at |p| = 0.1 G (measured 2.6e-6: the cavity's area
    change is nearly linear in p at this load)."""
    rest = section.solve(section.initial_state(), 0.0, 0.0)
    p = 0.1 * scene().matrix.G
    up = section.solve(rest.state, 0.0, p, 0.0).values
    down = section.solve(rest.state, 0.0, -p, 0.0).values
    a0 = rest.values["area"]
    assert up["area"] > a0 > down["area"]
    assert up["force"] < 0 < down["force"]
    assert (up["area"] - a0) == pytest.approx(a0 - down["area"], rel=1e-5)


def _rigid_table(v, q_per_v, k):
    """Section values of a rigid duct whose area falls linearly with v: a = a0 + q_per_v v."""
    vv, pp = np.linspace(-1e-4, 1e-4, 5), np.linspace(-1e7, 1e7, 5)
    values = {name: np.zeros((5, 5)) for name in FIELDS}
    values["area"] = 1e-8 + q_per_v * np.repeat(vv[:, None], 5, axis=1)
    values["conductance"][:] = k
    return SectionTable(vv, pp, values, np.zeros((5, 5), bool))


def test_lubrication_squeeze_flow_is_the_parabola():
    """Rigid duct losing area at q = 2e-7 m^2/s, k = 3e-17 m^4, mu = 4.5 Pa s, L = 10 mm on graded
    stations: p(z) = mu q (L^2 - z^2) / (2 k) to round-off, 1e-12 of p(0) (FV is exact for
    the parabola; measured 1.9e-15), from rest in one backward-Euler step."""
    L, mu, k, dt = 10e-3, 4.5, 3e-17, 1e-3
    q_per_v = 5e-4  # m^2 of area per m of v
    stations = Stations(
        np.concatenate([[0.0], np.cumsum(np.geomspace(1.0, 0.25, 20))])
        / np.sum(np.geomspace(1.0, 0.25, 20))
        * L
    )
    table = _rigid_table(None, q_per_v, k)
    v0, v1 = 0.0, -2e-7 / q_per_v * dt  # area loss rate q = 2e-7 m^2/s
    a_old = table("area", v0, np.zeros(len(stations.z)))
    p, _, its = flow_step(table, stations, v1, a_old, np.zeros(len(stations.z)), dt, mu, axial=False)
    exact = mu * 2e-7 * (L**2 - stations.z**2) / (2 * k)
    assert np.max(np.abs(p - exact)) < 1e-12 * exact[0]
    assert its <= 3


@pytest.fixture(scope="module")
def draft_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("slice")
    s = scene("numerics.mesh=draft", "numerics.steps_per_cycle=24")
    return s, out, run_slice(s, out, progress=False)


def test_slice_run_outputs_like_macfsi_run(draft_run):
    """history.csv has the coupled run's columns; summary.json and hysteresis.png are written;
    0 < Sigma < 1."""
    s, out, result = draft_run
    h = read_history(out / HISTORY_FILE)
    assert list(h) == list(RUN_COLUMNS)
    assert len(h["step"]) == s.n_steps + 1
    assert (out / "summary.json").exists() and (out / "hysteresis.png").exists()
    assert result.summary["status"] == "finished" and result.summary["model"] == "slice"
    assert 0.0 < result.summary["efficiency"] < 1.0
    # the start-up transient is gone by the steady cycle (measured 9.6e-6 at 24 steps per cycle)
    assert result.summary["efficiency_cycle_change"] < 1e-4


def test_slice_run_balances_mass_and_energy(draft_run):
    """Exit flow = cavity volume loss rate (to round-off, 1e-12 of its peak, every step:
    measured 9e-15); over the steady cycle boundary work = stored energy change + work on
    the fluid within 1e-4 of the work put in (measured 1.7e-5)."""
    s, out, result = draft_run
    h = read_history(out / HISTORY_FILE)
    loss = -history_rates(s.numerics.time_scheme, h["cavity_volume"], s.time_step)
    q = h["exit_flow_rate"][1:]
    assert np.max(np.abs(q - loss)) < 1e-12 * np.abs(q).max()
    assert abs(result.summary["energy_balance_error"]) < 1e-4


@pytest.mark.parametrize("interval", [0.0, math.inf], ids=["checkpoint each step", "only the first"])
def test_killed_slice_run_resumes_to_the_same_history(draft_run, tmp_path, monkeypatch, interval):
    """Interrupted after 10 steps, a resumed run ends with the uninterrupted run's history,
    whether its last checkpoint is of step 10 or of step 0 (checkpoints are written every
    CHECKPOINT_INTERVAL_S of wall time, and at the last step)."""
    s, out, _ = draft_run
    monkeypatch.setattr(slice_model, "CHECKPOINT_INTERVAL_S", interval)
    calls = {"n": 0}
    advance = SliceRun.advance

    def dying(self):
        calls["n"] += 1
        if calls["n"] > 10:
            raise KeyboardInterrupt
        return advance(self)

    monkeypatch.setattr(SliceRun, "advance", dying)
    with pytest.raises(KeyboardInterrupt):
        run_slice(s, tmp_path, progress=False)
    monkeypatch.setattr(SliceRun, "advance", advance)
    assert len(read_history(tmp_path / HISTORY_FILE)["step"]) == 11
    assert load_checkpoint(tmp_path, "slice")[1]["step"] == (10 if interval == 0 else 0)
    run_slice(s, tmp_path, resume=True, progress=False)
    assert load_checkpoint(tmp_path, "slice")[1]["step"] == s.n_steps  # the last step is kept
    a, b = read_history(out / HISTORY_FILE), read_history(tmp_path / HISTORY_FILE)
    for key in ("stress_avg", "p_center", "cavity_volume", "fluid_work"):
        np.testing.assert_allclose(b[key], a[key], rtol=1e-12, atol=1e-300)


def test_side_wall_closure_stops_the_run_with_a_diagnosis(tmp_path):
    """|A/H| = 0.04 squeezes the side walls shut near the exit: the run stops with status
    'closed', the z and phase of the closure (within the step that reaches it), and every
    finished step kept, none past the closure."""
    s = scene("numerics.mesh=draft", "numerics.steps_per_cycle=24", "loading.amplitude_ratio=-0.04")
    with pytest.raises(
        RunFailed,
        match=r"95 % closure at z = [\d.]+ mm, omega t = .* rad .*"
        r"contact is not modelled",
    ) as info:
        run_slice(s, tmp_path, progress=False)
    h = read_history(tmp_path / HISTORY_FILE)
    assert 1 < len(h["step"]) < s.n_steps
    assert np.all(h["closure_exit"] < 0.95)  # no state past closure is recorded
    omega_t = float(str(info.value).split("omega t = ")[1].split()[0])
    assert h["omega_t"][-1] <= omega_t <= h["omega_t"][-1] + 2 * math.pi / 24


def test_dynamic_solid_is_refused_before_any_work(tmp_path):
    """The slice model is quasi-static: solid_dynamics = dynamic is a SceneError naming both keys."""
    s = scene("numerics.solid_dynamics=dynamic")
    with pytest.raises(SceneError, match="numerics.solid_dynamics.*numerics.fidelity"):
        run_slice(s, tmp_path, progress=False)
    assert not any(tmp_path.iterdir())


def test_axial_strains_balance_the_total_axial_force(section, tmp_path):
    """Generalized plane strain along the tube: the total axial force (solid N - p a) is the
    same at every station, the strains integrate to zero, and a uniform pressure gives
    eps = 0 (each to round-off, 1e-12; measured 3e-16, 9e-17, 1.4e-18)."""
    from orchestrator.models.slice import axial_strains, section_values

    s = scene()
    table = SectionTable.build(section, s.amplitude, 5e6, n_v=5, n_p=5)
    z = np.linspace(0.0, 10e-3, 11)
    L = Stations(z).lengths
    p = 5e6 * (1 - (z / 10e-3) ** 2)
    eps = axial_strains(table, L, 0.5 * s.amplitude, p)
    total = section_values(table, 0.5 * s.amplitude, p, eps, "axial_force") - p * section_values(
        table, 0.5 * s.amplitude, p, eps, "area"
    )
    assert np.ptp(total) < 1e-12 * np.abs(total).max()
    assert abs(np.sum(L * eps)) < 1e-12 * np.abs(eps).max() * z[-1]
    assert eps[0] > 0 > eps[-1]  # the pressurised centre stretches, the exit shortens
    uniform = axial_strains(table, L, 0.5 * s.amplitude, np.full_like(z, 2e6))
    assert np.abs(uniform).max() < 1e-12


@pytest.mark.parametrize(
    "overrides",
    [
        ["fluid.mu=0.005"],
        ["fluid.mu=0.05"],  # omega*mu = 0.1 pi, 1 pi Pa
        ["matrix.nu=0.4999"],
        ["numerics.steps_per_cycle=8"],
        ["numerics.steps_per_cycle=144"],
    ],
    ids=["omega_mu_0.1pi", "omega_mu_1pi", "nu_0.4999", "steps_8", "steps_144"],
)
def test_slice_extremes_end_in_a_balanced_result(overrides, tmp_path):
    """Small omega*mu, nu = 0.4999, 8 and 144 steps per cycle: each run finishes with
    0 <= Sigma <= 1 and the energy balance closed within 1e-4 of the input (measured:
    5.8e-9, 5.8e-8, 1.7e-5, 5.6e-6, 9.0e-6 in the order of the ids)."""
    s = scene("numerics.mesh=draft", *overrides)
    summary = run_slice(s, tmp_path, progress=False).summary
    assert summary["status"] == "finished"
    assert 0.0 <= summary["efficiency"] <= 1.0
    assert abs(summary["energy_balance_error"]) < 1e-4
    assert "warnings" not in summary


@pytest.mark.parametrize(
    "overrides",
    # with BDF2 the draft exit reaches 95 % at A/H = -0.02 no more: found with backward Euler
    [["fluid.mu=50"], ["loading.amplitude_ratio=-0.02", "numerics.time_scheme=euler"]],
    ids=["omega_mu_1000pi", "A_H_0.02"],
)
def test_exit_closes_at_large_omega_mu_or_amplitude(overrides, tmp_path):
    """omega*mu = 1000 pi Pa, or |A/H| = 0.02: the pressurised centre stretches, the sections
    at the exit shorten, and the side walls there reach 95 % closure (the reference's contact
    regime): the run stops with status 'closed' and says where and when."""
    s = scene("numerics.mesh=draft", *overrides)
    with pytest.raises(RunFailed, match=r"95 % closure at z = 10 mm, omega t = [\d.]+ rad"):
        run_slice(s, tmp_path, progress=False)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "closed" and summary["steps"] > 0


def test_sigma_rises_with_omega_mu_from_elastic_to_viscous(tmp_path):
    """omega*mu = 0.1 pi -> Sigma ~ 0 (the fluid leaves freely), 100 pi -> Sigma > 0.5, monotone
    over the decades in between at the reference amplitude (draft sections)."""
    sigmas = [
        run_slice(scene("numerics.mesh=draft", f"fluid.mu={mu}"), tmp_path / str(mu), progress=False).summary[
            "efficiency"
        ]
        for mu in (0.005, 0.05, 0.5, 5.0)
    ]
    assert sigmas[0] < 0.005 and sigmas[-1] > 0.5
    assert np.all(np.diff(sigmas) > 0), sigmas


def test_slice_outside_its_range_runs_but_says_so(tmp_path):
    """Re ~ 1 (omega = 200 pi, mu = 0.03 Pa s): the slice model neglects fluid inertia; a forced
    slice run finishes and its summary warns with the Reynolds number and the threshold."""
    s = scene("numerics.mesh=draft", "loading.omega=200 pi rad/s", "fluid.mu=0.03")
    summary = run_slice(s, tmp_path, progress=False).summary
    assert summary["status"] == "finished"
    assert any("Reynolds number" in w and ">= 1" in w for w in summary["warnings"])


def test_a_flow_step_that_overshoots_near_closure_is_split_and_ends_closed(tmp_path, caplog):
    """Coarse sections, A/H = -0.015, omega*mu = 450 pi Pa: near omega t = 1.7 rad the exit
    conductance collapses within one step and the lubrication Newton of the full step
    does not converge (measured: last correction 2.9e9 Pa). The step is split into
    substeps, and the run ends as closed, at the exit, within step 10, with every
    finished state kept (it used to end as 'failed' with the Newton message). Backward
    Euler: the case was found with it."""
    s = scene(
        "loading.amplitude_ratio=-0.015", "fluid.mu=22.5", "numerics.cycles=0.5", "numerics.time_scheme=euler"
    )
    with caplog.at_level(logging.INFO, logger="orchestrator.models.slice"):
        with pytest.raises(
            RunFailed, match=r"95 % closure at z = 10 mm, omega t = 1\.6\d+ rad \(in step 10\)"
        ):
            run_slice(s, tmp_path, progress=False)
    assert "splitting the step" in caplog.text
    out = json.loads((tmp_path / "summary.json").read_text())
    assert out["status"] == "closed" and out["closed_at"]["stage"] == "within step"
    assert out["closed_at"]["z"] == pytest.approx(s.geometry.tube_half_length)
    assert read_history(tmp_path / HISTORY_FILE)["step"].tolist() == list(range(10))
