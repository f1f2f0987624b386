"""Observed order, Richardson extrapolation and GCI against values computed by hand.

Each sequence is f(h) = f0 + C h^p sampled on chosen sizes, so the order, the limit f0
and Roache's U = Fs |f1 - f2| / (r21^p - 1) are known in closed form (worked out in the
comments). Exact sequences are reproduced to 1e-12 relative (the order's fixed point
stops at 1e-12; measured: a few 1e-13); the bisection path to 1e-9.
"""

import math

import pytest

from orchestrator.problem.richardson import combine, estimate, extrapolate, observed_order

EXACT = 1e-12


def test_second_order_at_constant_ratio():
    """f = 10 + 0.01 h^2 at h = 1, 2, 4: e21 = 0.03, e32 = 0.12, p = log2(4) = 2,
    f_ext = 10.01 - 0.03 / 3 = 10, U = 1.25 * 0.03 / 3 = 0.0125, GCI = 0.0125 / 10.01;
    the asymptotic ratio with the formal order is (0.12 / 3) / (4 * 0.03 / 3) = 1."""
    e = estimate([10.01, 10.04, 10.16], [1.0, 2.0, 4.0], formal_order=2)
    assert e.status == "asymptotic" and e.warning == ""
    assert e.observed_order == pytest.approx(2.0, rel=EXACT)
    assert e.order == e.observed_order and e.safety_factor == 1.25
    assert e.extrapolated == pytest.approx(10.0, rel=EXACT)
    assert e.uncertainty == pytest.approx(0.0125, rel=1e-9)
    assert e.gci == pytest.approx(0.0125 / 10.01, rel=1e-9)
    assert e.approximate_error == pytest.approx(0.03 / 10.01, rel=1e-9)
    assert e.extrapolated_error == pytest.approx(0.01 / 10.0, rel=1e-9)
    assert e.asymptotic_ratio == pytest.approx(1.0, rel=1e-9)
    assert e.band == pytest.approx((10.01 - 0.0125, 10.01 + 0.0125), rel=EXACT)


def test_first_order_at_constant_ratio():
    """f = 2 - 0.1 h at h = 0.5, 1, 2: e21 = -0.05, e32 = -0.1, p = 1, f_ext = 1.95 + 0.05 = 2,
    U = 1.25 * 0.05 / (2 - 1) = 0.0625."""
    e = estimate([1.95, 1.9, 1.8], [0.5, 1.0, 2.0], formal_order=1)
    assert e.status == "asymptotic"
    assert e.observed_order == pytest.approx(1.0, rel=EXACT)
    assert e.extrapolated == pytest.approx(2.0, rel=EXACT)
    assert e.uncertainty == pytest.approx(0.0625, rel=1e-9)


@pytest.mark.parametrize(
    "sizes, fine_pair_divisor",
    [
        # the mesh family: 84 / 56 / 28 layers, h1 : h2 : h3 = 1 : 1.5 : 3 (r21 = 1.5, r32 = 2)
        ((1.0, 1.5, 3.0), 1.5**2 - 1),
        # the other way round: r21 = 2, r32 = 1.5
        ((1.0, 2.0, 3.0), 2.0**2 - 1),
    ],
)
def test_second_order_at_the_ratios_of_the_mesh_family(sizes, fine_pair_divisor):
    """f = 10 + 0.01 h^2: Celik's fixed point gives p = 2 with unequal ratios; f_ext = 10;
    U = 1.25 * (0.01 (h2^2 - h1^2)) / (r21^2 - 1) = 1.25 * 0.01 h1^2 = 0.0125."""
    f = [10 + 0.01 * h**2 for h in sizes]
    e = estimate(f, sizes, formal_order=2)
    assert e.ratios == pytest.approx((sizes[1] / sizes[0], sizes[2] / sizes[1]), rel=EXACT)
    assert e.status == "asymptotic"
    assert e.observed_order == pytest.approx(2.0, rel=EXACT)
    assert e.extrapolated == pytest.approx(10.0, rel=EXACT)
    assert e.uncertainty == pytest.approx(1.25 * (f[1] - f[0]) / fine_pair_divisor, rel=EXACT)
    assert e.uncertainty == pytest.approx(0.0125, rel=1e-9)


def test_first_order_at_unequal_ratios():
    """f = 2 - 0.1 h at h = 1, 2, 3: equal differences (ratio 1), which p = 1 fits since
    (3 - 2) / (2 - 1) = 1; f_ext = 1.9 + 0.1 / (2 - 1) = 2."""
    assert observed_order(1.9, 1.8, 1.7, 2.0, 1.5) == pytest.approx(1.0, rel=EXACT)
    assert extrapolate(1.9, 1.8, 2.0, 1.0) == pytest.approx(2.0, rel=EXACT)


def test_very_unequal_ratios_where_the_fixed_point_does_not_contract():
    """r21 = 1.2, r32 = 3 (the iteration map's slope is 1 - ln 3 / ln 1.2 = -5): the
    bisection gives p = 2 for f = 10 + 0.01 h^2 at h = 1, 1.2, 3.6."""
    f = [10 + 0.01 * h**2 for h in (1.0, 1.2, 3.6)]
    assert observed_order(*f, 1.2, 3.0) == pytest.approx(2.0, rel=1e-9)


def test_oscillatory_convergence_is_reported_with_no_order():
    """f = 1.0, 1.1, 0.95: the differences 0.1 and -0.15 change sign: no order, no
    extrapolation, U = 3 x spread = 3 x (1.1 - 0.95) = 0.45."""
    e = estimate([1.0, 1.1, 0.95], [1.0, 2.0, 4.0], formal_order=2)
    assert e.status == "oscillatory" and "change sign" in e.warning
    assert math.isnan(e.observed_order) and math.isnan(e.order)
    assert e.extrapolated == 1.0
    assert e.uncertainty == pytest.approx(0.45, rel=1e-9)
    assert math.isnan(observed_order(1.0, 1.1, 0.95, 2.0, 2.0))


def test_a_sequence_outside_the_asymptotic_range_falls_back_and_still_covers_the_error():
    """f = 1 + h + 10 h^3 at h = 0.1, 0.2, 0.4 (formal order 1): f = 1.11, 1.28, 2.04,
    p = log2(0.76 / 0.17) = 2.1605, outside [0.5, 1.5]. The fallback Fs = 3 with order
    min(2.16, 1) = 1: U = 3 * 0.17 / (2 - 1) = 0.51, f_ext = 1.11 - 0.17 = 0.94. It covers the
    true error |1.11 - 1| = 0.11, which Fs = 1.25 with the observed order
    (1.25 * 0.17 / (2^2.16 - 1) = 0.067) would not."""
    e = estimate([1.11, 1.28, 2.04], [0.1, 0.2, 0.4], formal_order=1)
    assert e.status == "not_asymptotic" and "outside the asymptotic band" in e.warning
    assert e.observed_order == pytest.approx(math.log2(0.76 / 0.17), rel=1e-9)
    assert e.order == 1.0 and e.safety_factor == 3.0
    assert e.uncertainty == pytest.approx(0.51, rel=1e-9)
    assert e.extrapolated == pytest.approx(0.94, rel=1e-9)
    assert abs(e.fine - 1.0) <= e.uncertainty
    assert 1.25 * 0.17 / (2**e.observed_order - 1) < abs(e.fine - 1.0)


def test_an_order_below_the_band_is_used_as_observed():
    """f = 1 + h^0.5 at h = 1, 4, 16 (formal 2): f = 2, 3, 5, p = log4(2) = 0.5 < 1, so
    Fs = 3 with min(0.5, 2) = 0.5: U = 3 * 1 / (4^0.5 - 1) = 3, f_ext = 2 - 1 = 1 (exact)."""
    e = estimate([2.0, 3.0, 5.0], [1.0, 4.0, 16.0], formal_order=2)
    assert e.status == "not_asymptotic"
    assert e.order == pytest.approx(0.5, rel=EXACT)
    assert e.uncertainty == pytest.approx(3.0, rel=1e-9)
    assert e.extrapolated == pytest.approx(1.0, rel=1e-9)


def test_differences_that_grow_under_refinement_give_no_order():
    """f = 1.0, 1.1, 1.15: e21 = 0.1 > e32 = 0.05, p = log2(0.5) = -1 (Celik's |.| would
    make it +1): irregular, U = 3 x 0.15."""
    assert observed_order(1.0, 1.1, 1.15, 2.0, 2.0) == pytest.approx(-1.0, rel=EXACT)
    e = estimate([1.0, 1.1, 1.15], [1.0, 2.0, 4.0], formal_order=1)
    assert e.status == "irregular" and math.isnan(e.order)
    assert e.uncertainty == pytest.approx(0.45, rel=1e-9)
    # the fine pair equal, the coarse one not: no order either (not U = 0)
    e = estimate([1.0, 1.0, 1.2], [1.0, 2.0, 4.0], formal_order=1)
    assert e.status == "irregular" and e.uncertainty == pytest.approx(0.6, rel=1e-9)


def test_two_levels_fall_back_to_fs_3_with_the_formal_order():
    """f = 10.01, 10.04 at h = 1, 2 (formal 2): U = 3 * 0.03 / 3 = 0.03, f_ext = 10."""
    e = estimate([10.01, 10.04], [1.0, 2.0], formal_order=2)
    assert e.status == "two_levels" and "two levels only" in e.warning
    assert math.isnan(e.observed_order) and e.order == 2.0 and e.safety_factor == 3.0
    assert e.uncertainty == pytest.approx(0.03, rel=1e-9)
    assert e.extrapolated == pytest.approx(10.0, rel=1e-9)
    assert math.isnan(e.asymptotic_ratio)


def test_levels_outside_one_family_fall_back_and_keep_the_order_for_information():
    """The same exact p = 2 sequence, declared not systematic: U = 3 * 0.03 / 3 = 0.03."""
    e = estimate([10.01, 10.04, 10.16], [1.0, 2.0, 4.0], formal_order=2, systematic=False)
    assert e.status == "not_systematic" and "not one refinement family" in e.warning
    assert e.observed_order == pytest.approx(2.0, rel=EXACT)
    assert e.uncertainty == pytest.approx(0.03, rel=1e-9)


@pytest.mark.parametrize(
    "values",
    [
        [0.5, 0.5, 0.5],
        [1.0, 1.0 + 2e-16, 1.0 - 2e-16],  # a sign change, at round-off
        [0.0, 0.0, 0.0],
        [3.0, 3.0],
    ],
)
def test_solutions_converged_to_round_off_give_no_division_by_zero(values):
    """Differences within 1e-12 of the values: converged, U = the largest difference."""
    e = estimate(values, [1.0, 2.0, 4.0][: len(values)], formal_order=2)
    assert e.status == "converged" and e.warning == ""
    assert e.uncertainty == max(abs(b - a) for a, b in zip(values, values[1:])) <= 5e-16
    assert e.extrapolated == values[0]


def test_order_of_input_and_extra_levels():
    """Levels may come coarse first; with four, the three finest are used."""
    fine_first = estimate([10.01, 10.04, 10.16], [1.0, 2.0, 4.0], 2)
    assert estimate([10.16, 10.04, 10.01], [4.0, 2.0, 1.0], 2) == fine_first
    assert estimate([10.01, 10.04, 10.16, 99.0], [1.0, 2.0, 4.0, 8.0], 2) == fine_first


def test_combined_uncertainty_is_the_sum_around_the_shared_value():
    """Mesh U = 0.0125 (f_ext 10), time U = 0.03 (f_ext 10.01 - 0.03 / 3 = 10.0), one
    fine value 10.01: U = 0.0425, extrapolated 10.01 + (10 - 10.01) + (10 - 10.01) = 9.99."""
    mesh = estimate([10.01, 10.04, 10.16], [1.0, 2.0, 4.0], 2)
    time = estimate([10.01, 10.04], [0.5, 1.0], 2)
    c = combine(mesh, time)
    assert c.value == 10.01
    assert c.uncertainty == pytest.approx(0.0425, rel=1e-9)
    assert c.relative == pytest.approx(0.0425 / 10.01, rel=1e-9)
    assert c.extrapolated == pytest.approx(9.99, rel=1e-9)
    with pytest.raises(ValueError, match="share their finest solution"):
        combine(mesh, estimate([10.02, 10.04], [0.5, 1.0], 2))


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: estimate([1.0], [1.0], 2), r"values: at least 2 levels are needed, got 1"),
        (lambda: estimate([1.0, 2.0], [1.0, 2.0, 3.0], 2), r"one length, got 2 and 3"),
        (lambda: estimate([1.0, math.nan], [1.0, 2.0], 2), r"values\[1\] = nan must be a finite number"),
        (lambda: estimate([1.0, 2.0], [1.0, -2.0], 2), r"sizes\[1\] = -2.0 must be > 0"),
        (lambda: estimate([1.0, 2.0], [1.0, 1.0], 2), r"sizes = \[1.0, 1.0\] must be distinct"),
        (lambda: estimate([1.0, 2.0], [1.0, 2.0], 0), r"formal_order = 0 must be > 0"),
        (lambda: estimate([1.0, 2.0], [1.0, 2.0], 2, roundoff=-1.0), r"roundoff = -1.0 must be >= 0"),
        (lambda: observed_order(1, 2, 3, 1.0, 2.0), r"r21 = 1.0 must be > 1"),
        (lambda: observed_order(1, 2, 3, 2.0, 0.5), r"r32 = 0.5 must be > 1"),
        (lambda: observed_order(1, 2, math.inf, 2.0, 2.0), r"f3 = inf must be a finite number"),
        (lambda: extrapolate(1, 2, 2.0, -1.0), r"order = -1.0 must be > 0"),
    ],
)
def test_bad_input_is_one_line_naming_the_parameter_and_its_range(call, message):
    with pytest.raises(ValueError, match=message) as info:
        call()
    assert "\n" not in str(info.value)
