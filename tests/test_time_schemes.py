"""The fluid's time schemes: the rates they imply, and the slice model's observed order."""

import shutil

import numpy as np
import pytest

from orchestrator.models.slice import run_slice
from orchestrator.outputs.layout import SLICE_TABLE_FILE
from orchestrator.problem.richardson import extrapolate, observed_order
from orchestrator.problem.scene import SceneError, load_scene
from orchestrator.problem.time_schemes import history_rates, rate_terms


def test_bdf2_differentiates_a_quadratic_exactly_after_its_euler_start():
    """BDF2 is exact for quadratics in t; its first step (backward Euler) for linear ones."""
    dt = 0.1
    t = dt * np.arange(6)
    y = 3.0 + 2.0 * t - 5.0 * t**2
    rates = history_rates("bdf2", y, dt)
    np.testing.assert_allclose(rates[1:], 2.0 - 10.0 * t[2:], atol=1e-12)
    assert rates[0] == pytest.approx((y[1] - y[0]) / dt, rel=1e-14)
    np.testing.assert_allclose(history_rates("euler", y, dt), np.diff(y) / dt, rtol=1e-14)


def test_rate_terms_are_the_history_rates_one_step_at_a_time():
    dt, y = 0.5, np.array([1.0, 1.5, 1.2, 2.0])
    for scheme in ("euler", "bdf2"):
        c0, h = rate_terms(scheme, np.array(y[2]), np.array(y[1]))
        assert (c0 * y[3] - h) / dt == pytest.approx(history_rates(scheme, y, dt)[2], rel=1e-14)
    assert rate_terms("bdf2", np.array(1.0), None) == (1.0, 1.0)  # the first step: Euler


def test_an_unknown_scheme_is_refused_by_name():
    with pytest.raises(ValueError, match="time scheme"):
        history_rates("crank-nicolson", np.zeros(3), 1.0)
    with pytest.raises(SceneError, match="numerics.time_scheme"):
        load_scene("cases/default.toml", ["numerics.time_scheme=rk4"])


def _finest_order(values):
    """Observed order of the three finest of solutions at dt halving each time (coarsest first)."""
    return observed_order(values[-1], values[-2], values[-3], 2.0, 2.0)


@pytest.mark.slow
def test_the_slice_models_sigma_converges_at_second_order_with_bdf2(tmp_path):
    """Slice model, draft, 1.5 cycles at 18 / 36 / 72 / 144 steps per cycle (one section
    table). Observed orders of Sigma's successive differences: BDF2 1.62, 1.66 (1.91 with
    288 steps: pre-asymptotic at 18 steps), backward Euler 1.27, 1.20 (1.13). Asserted: the
    finest BDF2 order within 0.15 of 1.66 and 0.3 above Euler's; BDF2 at 36 steps
    within 0.3 % of its extrapolated limit (measured 0.20 %), Euler's 3 % off."""
    sigma: dict[str, list[float]] = {"euler": [], "bdf2": []}
    table = None
    for scheme in sigma:
        for n in (18, 36, 72, 144):
            out = tmp_path / f"{scheme}_{n}"
            if table is not None:
                out.mkdir()
                shutil.copy(table, out / SLICE_TABLE_FILE)  # same key: steps do not enter it
            s = load_scene(
                "cases/default.toml",
                [
                    "numerics.fidelity=slice",
                    "numerics.mesh=draft",
                    f"numerics.time_scheme={scheme}",
                    f"numerics.steps_per_cycle={n}",
                ],
            )
            sigma[scheme].append(run_slice(s, out, progress=False).summary["efficiency"])
            table = table or out / SLICE_TABLE_FILE

    bdf2, euler = _finest_order(sigma["bdf2"]), _finest_order(sigma["euler"])
    assert bdf2 == pytest.approx(1.66, abs=0.15)
    assert bdf2 - euler > 0.3
    limit = extrapolate(sigma["bdf2"][-1], sigma["bdf2"][-2], 2.0, bdf2)
    assert abs(sigma["bdf2"][1] / limit - 1) < 3e-3
    assert abs(sigma["euler"][1] / limit - 1) > 2e-2


@pytest.mark.slow
@pytest.mark.openfoam
def test_the_3d_models_sigma_approaches_second_order_with_bdf2(tmp_path):
    """3D coupled run (default elements), draft, one cycle at 18 / 36 / 72 / 144 steps per
    cycle: BDF2's Sigma 0.61074 / 0.60944 / 0.60874 / 0.60852, observed orders 0.90 then
    1.72 (pre-asymptotic at 18 steps, as the slice model), 36 steps 0.17 % above the
    extrapolated limit 0.60843; backward Euler's 0.5904 at 36 steps is 2.9 % below it
    (its orders 1.26, 1.22). Asserted: the finest order within 0.25 of 1.72 and 36 steps
    within 0.3 % of the limit (the fluid/time issue's target). 6 min 41 s on 2 cores."""
    from orchestrator.models.fsi import run_coupled

    sigma = []
    for n in (18, 36, 72, 144):
        s = load_scene(
            "cases/default.toml",
            [
                "numerics.mesh=draft",
                "numerics.cycles=1",
                "numerics.vtu_interval=0",
                f"numerics.steps_per_cycle={n}",
            ],
        )
        assert s.numerics.time_scheme == "bdf2"
        result = run_coupled(s, tmp_path / str(n), progress=False, plot=False)
        sigma.append(result.summary["efficiency"])
    order = _finest_order(sigma)
    assert order == pytest.approx(1.72, abs=0.25)
    limit = extrapolate(sigma[-1], sigma[-2], 2.0, order)
    assert abs(sigma[1] / limit - 1) < 3e-3
