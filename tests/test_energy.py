"""Single-cycle efficiency against stress histories whose value is known exactly.

Strain history of the reference load: eps(t) = (eps0/2)(1 - cos omega t).
Exact values come from adaptive quadrature of the analytic power (scipy.integrate.quad,
root-split at the sign changes), independent of the trapezoidal sums under test.
"""

import math

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import brentq

from orchestrator.outputs.energy import cycle_change, cycle_energy, steady_cycle

OMEGA = 2 * math.pi * 10.0
T = 2 * math.pi / OMEGA
EPS0 = -0.025


def strain(t):
    return 0.5 * EPS0 * (1 - np.cos(OMEGA * t))


def strain_rate(t):
    return 0.5 * EPS0 * OMEGA * np.sin(OMEGA * t)


def kelvin_voigt(t, k=1e6, eta=2e4):
    return k * strain(t) + eta * strain_rate(t)


def standard_linear_solid(t, e1=1e6, e2=3e6, tau=4e-3):
    """Spring e1 parallel to a Maxwell arm (e2, relaxation time tau), steady state."""
    # The constant part of the strain does not load the Maxwell arm in steady state.
    z = 1j * OMEGA * tau / (1 + 1j * OMEGA * tau)
    maxwell = -0.5 * EPS0 * e2 * np.real(z * np.exp(1j * OMEGA * t))
    return e1 * strain(t) + maxwell


def exact_cycle(stress_fn):
    """(dissipated, positive work) by adaptive quadrature of p = sigma * eps_dot."""
    power = lambda t: stress_fn(t) * strain_rate(t)
    grid = np.linspace(0, T, 721)
    p = power(grid)
    cuts = (
        [0.0]
        + [
            brentq(power, a, b, xtol=1e-15)
            for a, b, pa, pb in zip(grid[:-1], grid[1:], p[:-1], p[1:])
            if pa * pb < 0
        ]
        + [T]
    )
    parts = [quad(power, a, b, epsabs=0, epsrel=1e-12, limit=200)[0] for a, b in zip(cuts[:-1], cuts[1:])]
    return sum(parts), sum(x for x in parts if x > 0)


def sampled(stress_fn, steps_per_cycle, cycles=1.5):
    t = np.arange(int(round(cycles * steps_per_cycle)) + 1) * T / steps_per_cycle
    return t, strain(t), stress_fn(t)


def test_elastic_solid_dissipates_nothing():
    """sigma = k eps: the trapezoidal loop area telescopes to zero (round-off)."""
    t, e, s = sampled(lambda t: 5e6 * strain(t), 36)
    ce = cycle_energy(t, e, s, T)
    assert ce.energy_input > 0
    assert abs(ce.efficiency) < 1e-12


def test_viscous_body_returns_nothing():
    """sigma = eta eps_dot: every work increment is >= 0, so Sigma = 1 exactly."""
    t, e, s = sampled(lambda t: 3e4 * strain_rate(t), 36)
    assert cycle_energy(t, e, s, T).efficiency == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("model", [kelvin_voigt, standard_linear_solid])
def test_viscoelastic_efficiency_converges_to_exact_at_second_order(model):
    """Sigma, W_diss and W_in vs quadrature: within 1e-3 at 144 steps per cycle (the
    trapezoidal sums' error there, measured: 3.2e-4, 2.3e-4, 1.6e-4 at most), and the
    observed order of the efficiency error between 144 and 576 steps is 2 +- 0.3."""
    w_diss, w_in = exact_cycle(model)
    sigma_exact = w_diss / w_in
    errors = []
    for n in (144, 576):
        ce = cycle_energy(*sampled(model, n), T)
        errors.append(abs(ce.efficiency - sigma_exact))
        if n == 144:
            assert ce.energy_dissipated == pytest.approx(w_diss, rel=1e-3)
            assert ce.energy_input == pytest.approx(w_in, rel=1e-3)
            assert ce.efficiency == pytest.approx(sigma_exact, rel=1e-3)
    order = math.log(errors[0] / errors[1]) / math.log(4)
    assert 1.7 < order < 2.3
    assert 0 < sigma_exact < 1


def test_kelvin_voigt_loop_area_closed_form():
    """KV loop area = eta * integral of eps_dot^2 = eta pi omega eps0^2 / 4 (per cycle)."""
    eta = 2e4
    w_diss, _ = exact_cycle(kelvin_voigt)
    assert w_diss == pytest.approx(eta * math.pi * OMEGA * EPS0**2 / 4, rel=1e-10)


def test_steady_cycle_is_the_last_full_period():
    t = np.arange(55) * T / 36
    cyc = steady_cycle(t, T)
    assert t[cyc][0] == pytest.approx(t[-1] - T) and len(t[cyc]) == 37
    with pytest.raises(ValueError, match="less than one period"):
        steady_cycle(t[:20], T)


def test_a_periodic_history_has_no_cycle_change():
    """A steady viscoelastic loop: every full period gives the same Sigma, so the change
    from the cycle a quarter period earlier is round-off (1e-12; measured 0)."""
    assert cycle_change(*sampled(standard_linear_solid, 36), T) < 1e-12


def test_the_cycle_change_falls_with_the_start_up_transient():
    """The steady loop plus a transient c exp(-t/tau) (tau = T/2, c 1 % of the peak stress):
    Sigma's change from the cycle a quarter period earlier falls by exp(-T/tau) = e^-2 per
    period (within 1 %: the energy put in is not linear in the transient; measured 0.06-0.5 %
    over 1.25 / 2.25 / 3.25 and 1.5 / 2.5 cycles), and is nan below 1.25 cycles (no earlier
    full cycle)."""
    tau, c = T / 2, 0.01 * 0.5 * abs(EPS0) * 3e6

    def stress(t):
        return standard_linear_solid(t) + c * np.exp(-t / tau)

    for cycles in ((1.25, 2.25, 3.25), (1.5, 2.5)):
        changes = [cycle_change(*sampled(stress, 36, n), T) for n in cycles]
        for earlier, later in zip(changes[:-1], changes[1:]):
            assert later / earlier == pytest.approx(math.exp(-2.0), rel=0.01)
    assert math.isnan(cycle_change(*sampled(stress, 36, 1.2), T))


def test_a_run_whose_start_up_transient_has_not_died_out_says_so(caplog):
    """summary.json's ``efficiency_cycle_change``: round-off for the steady loop, and above
    ``CYCLE_CHANGE_WARNING`` (with a warning naming numerics.cycles) for the loop with a
    transient of a tenth of the peak stress decaying over half a period (measured 1.3e-2)."""
    from orchestrator.outputs.energy import CYCLE_CHANGE_WARNING
    from orchestrator.outputs.summary import cycle_figures
    from orchestrator.problem.scene import Scene

    scene = Scene()
    assert scene.period == pytest.approx(T)
    tau, c = T / 2, 0.1 * 0.5 * abs(EPS0) * 3e6

    def history(stress_fn):
        t, e, s = sampled(stress_fn, 36)
        return {"t": t, "strain": e, "stress_avg": s}

    with caplog.at_level("WARNING"):
        steady = cycle_figures(scene, history(standard_linear_solid))
    assert steady["efficiency_cycle_change"] < 1e-12 and not caplog.records
    with caplog.at_level("WARNING"):
        late = cycle_figures(scene, history(lambda t: standard_linear_solid(t) + c * np.exp(-t / tau)))
    assert late["efficiency_cycle_change"] > CYCLE_CHANGE_WARNING
    assert "transient has not died out" in caplog.text and "numerics.cycles" in caplog.text


def _cavity(scene, scheme, kick=0.0, at=0):
    """A cavity of volume V0 (1 - a (1 - cos omega t)) over 1.5 cycles whose exit flow is its
    volume loss in ``scheme``'s differences, the flow of step ``at`` raised by ``kick`` of
    the peak flow."""
    from orchestrator.problem.time_schemes import history_rates

    n = int(1.5 * scene.numerics.steps_per_cycle)
    t = np.arange(n + 1) * scene.time_step
    volume = 1e-9 * (1 - 0.01 * (1 - np.cos(scene.loading.omega * t)))
    q = np.r_[0.0, -history_rates(scheme, volume, scene.time_step)]
    q[at] += kick * np.abs(q).max()
    return {
        "t": t,
        "step": np.arange(n + 1),
        "omega_t": scene.loading.omega * t,
        "exit_flow_rate": q,
        "cavity_volume": volume,
    }


def test_the_mass_balance_is_measured_in_the_fluid_s_own_differences(caplog):
    """summary.json's ``flow_balance_error``: a BDF2 fluid's exit flow balances the cavity's
    BDF2 volume rate to round-off; in backward-Euler differences the same flow misses it by
    Euler's error, (dt/2) V'' against V', i.e. omega dt / 2 = pi/36 of the peak flow at 36
    steps per cycle (within 2 %, the peaks being sampled; measured 1.2 % below). Step 20's
    flow raised by 1 % of the peak shows there as 1e-2, above ``FLOW_BALANCE_WARNING``
    (5e-3), with a warning naming the coupling tolerance."""
    from orchestrator.outputs.summary import FLOW_BALANCE_WARNING, flow_balance
    from orchestrator.problem.scene import Scene

    scene = Scene()
    with caplog.at_level("WARNING"):
        exact = flow_balance(scene, _cavity(scene, "bdf2"), "bdf2")
    assert exact["flow_balance_error"] < 1e-12 and not caplog.records
    assert flow_balance(scene, _cavity(scene, "bdf2"), "euler")["flow_balance_error"] == pytest.approx(
        math.pi / 36, rel=0.02
    )
    with caplog.at_level("WARNING"):
        kicked = flow_balance(scene, _cavity(scene, "bdf2", kick=0.01, at=20), "bdf2")
    assert kicked["flow_balance_error"] == pytest.approx(0.01, rel=1e-9)
    assert FLOW_BALANCE_WARNING < 0.01
    assert kicked["flow_balance_at"] == {"step": 20, "omega_t": pytest.approx(20 * 2 * math.pi / 36)}
    assert "mass balance" in caplog.text and "coupling.tolerance" in caplog.text
