"""The accelerators on preCICE's elastic-tube-1d (bench/elastic_tube.py), the first windows.

Reference: preCICE's published run (tutorials commit 174d2db6) needs 20 iterations in the
first window and 138 in the first 15 (857 in 100). Measured here with the same settings
(bench/elastic_tube.py, configuration ``precice``): 20 and 146 (893 in 100); with our
defaults: 22 and 141 (645 in 100: fewer later, since the predictor extrapolates).
"""

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

_spec = importlib.util.spec_from_file_location(
    "elastic_tube", Path(__file__).resolve().parents[1] / "bench" / "elastic_tube.py"
)
et = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(et)

WINDOWS = 15


def test_fluid_in_a_rigid_tube_is_the_analytic_plug_flow():
    """Area held at a0, inlet velocity stepped from 10 to 10 + d: incompressible flow in a
    rigid tube moves as a plug, u = 10 + d everywhere; the momentum balance gives the
    pressure gradient dp/dx = -d / dt (linear p, exact on the grid) and the outlet pressure
    is the non-reflecting value 2 (c^2 - (c - d / 4)^2). Newton solves to 1e-10 relative:
    compared to 1e-9."""
    fluid = et.TubeFluid()
    old = fluid.initial()
    t = 0.01
    d = et.inlet_velocity(t) - et.inlet_velocity(0.0)
    u, p = fluid.step(old, old.a.copy(), et.DT, t)
    x = np.linspace(0.0, et.LENGTH, et.CELLS + 1)
    c = math.sqrt(et.C2)
    p_exact = 2.0 * (et.C2 - (c - d / 4.0) ** 2) + (et.LENGTH - x) * d / et.DT
    np.testing.assert_allclose(u, 10.0 + d, rtol=1e-9)
    np.testing.assert_allclose(p, p_exact, rtol=1e-9, atol=1e-9 * np.abs(p_exact).max())


def test_fluid_failure_is_a_non_finite_state():
    """A Newton that cannot converge (one iteration allowed) returns NaN, as the tutorial."""
    fluid = et.TubeFluid(newton_max=1)
    old = fluid.initial()
    u, p = fluid.step(old, old.a * 1.1, et.DT, et.DT)
    assert np.all(np.isnan(u)) and np.all(np.isnan(p))


@pytest.mark.parametrize("config, first, total", [("precice", 20, 146), ("defaults", 22, 141)])
def test_iqn_ils_converges_every_window_near_the_measured_count(config, first, total):
    """Every window converges (relative 1e-5 on area and pressure). Counts are exact
    integers here; a different BLAS may move an iteration by one in some windows, so the
    15-window total may exceed the measured one by 3 % and the first window by 1."""
    options = et.configurations([config])[config]
    out = et.run(options, WINDOWS)
    assert out["error"] == "" and len(out["iterations"]) == WINDOWS
    assert out["iterations"][0] <= first + 1
    assert sum(out["iterations"]) <= math.floor(1.03 * total)
