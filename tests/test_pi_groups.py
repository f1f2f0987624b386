"""Pi groups against the figures the reference study quotes for its similarity set."""

import math

import pytest

from orchestrator.problem.pi_groups import fluid_inertia, pi_groups
from orchestrator.problem.scene import load_scene


def groups(omega_pi, omega_mu_pi):
    """Reference similarity scene at omega = omega_pi * pi, omega*mu = omega_mu_pi * pi Pa."""
    mu = omega_mu_pi / omega_pi
    return pi_groups(
        load_scene("cases/default.toml", [f"loading.omega={omega_pi * math.pi}", f"fluid.mu={mu}"])
    )


def test_reynolds_range_of_the_similarity_study():
    """Reference: Re spans about 3e-4 .. 3e-1 over omega = 20..200 pi, omega*mu = 20..200 pi Pa.
    Tolerance: the figures round to 3.0 (half a unit of the last digit, 1.7 %; measured 1.6 %)."""
    assert groups(20, 200).reynolds == pytest.approx(3.0e-4, rel=0.05 / 3.0)
    assert groups(200, 20).reynolds == pytest.approx(3.0e-1, rel=0.05 / 3.0)


def test_solid_inertia_bounds_of_the_similarity_study():
    """Reference: rho H W omega^2 / E <= 3e-5 (matrix), <= 4e-7 (tube) at omega = 200 pi:
    2.9e-5 and 4.3e-7 to two digits (half a unit of the last; measured 0.14 %, 0.99 %)."""
    g = groups(200, 100)
    assert g.inertia_matrix == pytest.approx(2.9e-5, rel=0.05 / 2.9)
    assert g.inertia_tube == pytest.approx(4.3e-7, rel=0.05 / 4.3)
    assert g.solid_quasi_static and g.fluid_stokes
    assert "only through omega*mu" in g.regime()


def test_groups_that_do_not_depend_on_the_load():
    g = groups(20, 90)
    assert (g.height_to_length, g.width_to_height, g.amplitude_ratio) == (0.2, 0.5, -0.0125)
    assert g.stiffness_tube == pytest.approx(2e9 / (90 * math.pi))


def test_inertial_regime_is_reported():
    g = groups(200, 0.2)
    assert not g.fluid_stokes and "does not hold" in g.regime()


def test_the_fluid_is_quasi_steady_where_the_womersley_number_is_small():
    """Wo = a sqrt(omega rho / mu) of the half gap a = 50 um: 0.0058 at the default point,
    0.12 at omega = 200 pi, omega*mu = 20 pi Pa (hand-computed)."""
    default = load_scene("cases/default.toml")
    assert pi_groups(default).womersley == pytest.approx(
        5e-5 * math.sqrt(20 * math.pi * 970 / 4.5), rel=1e-12
    )
    assert pi_groups(default).womersley == pytest.approx(0.0058, rel=0.01)
    assert fluid_inertia(default) == "quasi-steady"
    fast = load_scene("cases/default.toml", [f"loading.omega={200 * math.pi}", "fluid.mu=0.1"])
    assert pi_groups(fast).womersley == pytest.approx(0.123, rel=0.01)
    assert fluid_inertia(fast) == "transient"
    forced = load_scene("cases/default.toml", ["numerics.fluid_inertia=transient"])
    assert fluid_inertia(forced) == "transient"


def test_the_fluid_case_drops_inertia_as_the_scene_resolves_it():
    from orchestrator.models.foam_fluid import fluid_config

    assert not fluid_config(load_scene("cases/default.toml")).inertia
    transient = load_scene("cases/default.toml", ["numerics.fluid_inertia=transient"])
    assert fluid_config(transient).inertia
    fast = load_scene("cases/default.toml", [f"loading.omega={200 * math.pi}", "fluid.mu=0.1"])
    assert fluid_config(fast).inertia
