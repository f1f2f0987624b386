"""The maximum search of ``macfsi optimum`` (orchestrator.problem.maximum) on closed forms.

A standard linear solid (spring k1 parallel to spring k2 in series with a dashpot of time
constant tau) under a sinusoidal strain has the phase tan(delta) = k2 w / (k1 (1 + w^2) +
k2 w^2) at w = omega tau, largest at w* = sqrt(k1 / (k1 + k2)). Its single-cycle
efficiency (dissipated / positive work, the reference's Sigma) is

    Sigma = 2 pi s / (2 cos(a) + s (pi + 2 a)),   s = sin(delta), a = asin(s),

increasing in s, so Sigma peaks at w* too: a maximum the search must find without being told.
"""

import math

import numpy as np
import pytest

from orchestrator.outputs.energy import cycle_energy
from orchestrator.problem.maximum import find_maximum


def sls_phase(w, k1=1.0, k2=3.0):
    return math.atan2(k2 * w, k1 * (1 + w * w) + k2 * w * w)


def sls_sigma(w, k1=1.0, k2=3.0):
    s = math.sin(sls_phase(w, k1, k2))
    a = math.asin(s)
    return 2 * math.pi * s / (2 * math.cos(a) + s * (math.pi + 2 * a))


def batch(f):
    calls = []

    def evaluate(xs):
        calls.append(len(xs))
        return [f(x) for x in xs]

    evaluate.calls = calls
    return evaluate


def test_the_sls_efficiency_formula_is_the_loop_integral_of_the_energy_module():
    """The closed form against orchestrator.outputs.energy on a sampled cycle (2000 steps:
    the trapezoid's error ~1e-6)."""
    w = 0.7
    d = sls_phase(w)
    t = np.linspace(0, 2.0, 4001)
    strain, stress = np.sin(2 * np.pi * t), np.sin(2 * np.pi * t + d)
    sigma = cycle_energy(t, strain, stress, 1.0).efficiency
    assert sigma == pytest.approx(sls_sigma(w), rel=1e-5)


def test_the_sls_maximum_is_found_at_sqrt_k1_over_k1_plus_k2():
    """k1 = 1, k2 = 3: w* = 0.5, searched over 0.01 ... 100 (four decades): the best point
    within rtol = 2 % (in ln w) of w*, the value within 1e-4 of the maximum, and the 1 %
    band around w* (the parabola's estimate; its ends measured against the closed form
    within 0.3 % of the maximum)."""
    f = batch(sls_sigma)
    r = find_maximum(f, 0.01, 100.0, rtol=0.02)
    assert r.status == "interior"
    assert abs(math.log(r.x / 0.5)) < 0.02
    assert r.value == pytest.approx(sls_sigma(0.5), abs=1e-4)
    lo, hi = r.flat_range
    assert lo < 0.5 < hi
    top = sls_sigma(0.5)
    for end in (lo, hi):
        assert sls_sigma(end) == pytest.approx(0.99 * top, abs=3e-3 * top)
    assert f.calls[0] == 7 and len(r.evaluations) <= 20  # one scan batch, then single points


def test_a_parabola_in_log_x_gives_its_vertex_and_exact_band():
    """f = 0.8 - 0.1 ln(x / 37)^2: the vertex to rtol, the 1 % band exactly (the parabola
    is the function): ln(x / 37) = +-sqrt(0.008 / 0.1)."""
    r = find_maximum(batch(lambda x: 0.8 - 0.1 * math.log(x / 37.0) ** 2), 1.0, 1000.0, rtol=0.01)
    assert r.status == "interior" and abs(math.log(r.x / 37.0)) < 0.01
    half = math.sqrt(0.008 / 0.1)
    assert r.flat_range == pytest.approx((37 * math.exp(-half), 37 * math.exp(half)), rel=1e-9)


def test_a_linear_search_finds_a_maximum_of_a_signed_key():
    """A/H-like range -0.02 ... -0.001 (linear in x): maximum of -(x + 0.007)^2 at -0.007."""
    r = find_maximum(batch(lambda x: 1 - 1e4 * (x + 0.007) ** 2), -0.02, -0.001, log=False, rtol=1e-4)
    assert r.status == "interior" and r.x == pytest.approx(-0.007, abs=1e-4)


@pytest.mark.parametrize(
    "f, status, x",
    [
        (lambda x: math.log(x), "at_upper", 1000.0),
        (lambda x: -math.log(x), "at_lower", 1.0),
    ],
)
def test_a_maximum_outside_the_range_is_reported_at_the_end(f, status, x):
    r = find_maximum(batch(f), 1.0, 1000.0)
    assert r.status == status and r.x == x
    assert "range" in r.message


def test_a_value_still_rising_at_closure_reports_the_feasibility_limit():
    """Runs beyond x = 300 stop (None): the limit is bisected to rtol in ln x and the best
    feasible point is at it."""
    r = find_maximum(batch(lambda x: math.log(x) if x < 300 else None), 1.0, 1000.0, rtol=0.01)
    assert r.status == "closure" and "closure" in r.message
    assert r.feasible_limit == r.x
    assert -0.01 < math.log(r.x / 300) <= 0


def test_an_interior_maximum_before_closure_is_interior():
    f = batch(lambda x: (0.8 - 0.1 * math.log(x / 20.0) ** 2) if x < 300 else None)
    r = find_maximum(f, 1.0, 1000.0, rtol=0.02)
    assert r.status == "interior" and abs(math.log(r.x / 20)) < 0.02
    # the limit is bisected only where it bounds the maximum; the closed scan points remain
    assert r.feasible_limit is None
    assert [x for x, v in r.evaluations if v is None] == pytest.approx([10**2.5, 1000.0])


def test_nothing_feasible_is_infeasible():
    r = find_maximum(batch(lambda x: None), 1.0, 10.0)
    assert r.status == "infeasible" and math.isnan(r.x)


@pytest.mark.parametrize(
    "kw, message",
    [
        ({"lo": 10.0, "hi": 1.0}, "need finite lo < hi"),
        ({"lo": -1.0, "hi": 1.0}, "a log search needs lo > 0"),
        ({"n_scan": 2}, "at least 3 scan points"),
        ({"rtol": 0.0}, "rtol = 0.0 must lie in"),
    ],
)
def test_bad_settings_are_refused(kw, message):
    args = {"lo": 1.0, "hi": 10.0} | kw
    with pytest.raises(ValueError, match=message):
        find_maximum(batch(math.log), **args)
