"""fidelity = "auto": the cheapest valid model from the Pi groups, recorded with its reasons."""

import json

import pytest

from orchestrator.models.driver import RunFailed
from orchestrator.problem.fidelity import SLENDER, choose_fidelity
from orchestrator.problem.pi_groups import REYNOLDS_STOKES, SOLID_INERTIA_QUASI_STATIC
from orchestrator.problem.scene import load_scene
from orchestrator.workflows.simulate import run_scene


def scene(*extra):
    return load_scene("cases/default.toml", ["numerics.fidelity=auto", *extra])


def test_reference_scene_gets_the_slice_model():
    """Default scene: inertia 3e-7, Re 7e-4, H/L_T = 0.2: quasi-static, Stokes, slender -> slice;
    the record holds the numbers and the thresholds."""
    c = choose_fidelity(scene())
    assert (c.model, c.solid_dynamics, c.fluid) == ("slice", "quasi-static", "stokes")
    assert c.numbers["reynolds"] == pytest.approx(970 * 0.025e-3 * 20 * 3.141592653589793 * 2e-3 / 4.5)
    assert c.thresholds == {
        "solid_inertia": SOLID_INERTIA_QUASI_STATIC,
        "reynolds": REYNOLDS_STOKES,
        "height_to_length": SLENDER,
    }
    applied = c.apply(scene())
    assert applied.numerics.fidelity == "slice" and applied.numerics.solid_dynamics == "quasi-static"


@pytest.mark.parametrize(
    "overrides, model, dynamics, fluid",
    [
        (["loading.omega=200 pi rad/s", "fluid.mu=0.001"], "3d", "quasi-static", "navier-stokes"),
        (["geometry.tube_half_length=5 mm"], "3d", "quasi-static", "stokes"),
        (["loading.omega=1e5", "fluid.mu=1e3"], "3d", "dynamic", "stokes"),
    ],
    ids=["reynolds_30", "short_tube", "solid_inertia"],
)
def test_each_condition_that_fails_sends_the_scene_to_3d(overrides, model, dynamics, fluid):
    """Re >= 1, H/L_T > 0.25 or rho H W omega^2/E >= 1e-3 each rule out the slice model; the
    reasons say which number crossed which threshold."""
    c = choose_fidelity(scene(*overrides))
    assert (c.model, c.solid_dynamics, c.fluid) == (model, dynamics, fluid)
    assert any(">=" in r or ">" in r for r in c.reasons)
    assert "3D coupled run" in c.reasons[-1]


def test_auto_run_records_the_choice_in_summary(tmp_path):
    """run_scene with fidelity = auto runs the chosen model; summary.json says what and why."""
    result = run_scene(
        scene("numerics.mesh=draft", "numerics.steps_per_cycle=12", "numerics.cycles=1.0"),
        tmp_path,
        progress=False,
    )
    record = json.loads((tmp_path / "summary.json").read_text())["fidelity"]
    assert record["requested"] == "auto" and record["model"] == "slice"
    assert record == result.summary["fidelity"]
    assert result.summary["model"] == "slice"


def test_failed_auto_run_still_records_the_choice(tmp_path):
    """A run that stops (side-wall closure at A/H = -0.02, measured: at the exit in step 10,
    before the peak; A/H = -0.04 is refused up front, the dry section closes at -0.0246)
    keeps the fidelity record too."""
    with pytest.raises(RunFailed, match="closure"):
        run_scene(
            scene("numerics.mesh=draft", "numerics.steps_per_cycle=24", "loading.amplitude_ratio=-0.02"),
            tmp_path,
            progress=False,
        )
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "closed" and summary["fidelity"]["model"] == "slice"
