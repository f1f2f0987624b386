"""Scenes: TOML + overrides -> validated SI dataclasses; bad input is named before any work."""

import math

import pytest

from orchestrator.problem.scene import Scene, SceneError, load_scene, scene_from_dict, write_scene
from orchestrator.problem.units import to_si

DEFAULT = "cases/default.toml"


def test_default_case_file_is_the_reference_scene():
    """cases/default.toml spells out the dataclass defaults (the reference study) in units."""
    assert load_scene(DEFAULT) == Scene()


def test_reference_values_in_si():
    s = Scene()
    assert s.geometry.cell_height == 2e-3 and s.tube.E == 2e9 and s.matrix.G == 1e7
    assert s.loading.omega == pytest.approx(20 * math.pi)
    assert s.amplitude == pytest.approx(-0.0125 * 2e-3)
    assert s.n_steps == 54 and s.time_step == pytest.approx(0.1 / 36)


def test_top_displacement_follows_the_reference_cycle():
    """v(t) = (A/2)(1 - cos omega t): 0 at t=0, A at half period, 0 after a period."""
    s = Scene()
    assert s.top_displacement(0.0) == 0.0
    assert s.top_displacement(s.period / 2) == pytest.approx(s.amplitude)
    assert abs(s.top_displacement(s.period)) < 1e-20


@pytest.mark.parametrize(
    "text, dim, si",
    [
        ("2 mm", "m", 2e-3),
        ("2000 MPa", "Pa", 2e9),
        ("20 pi rad/s", "rad/s", 20 * math.pi),
        ("4.5 Pa s", "Pa s", 4.5),
        ("10 Hz", "rad/s", 20 * math.pi),
        (3.0, "m", 3.0),
        ("pi rad/s", "rad/s", math.pi),
    ],
)
def test_units_convert_to_si(text, dim, si):
    assert to_si(text, dim) == pytest.approx(si)


def test_overrides_are_typed_and_win_over_the_file():
    s = load_scene(
        DEFAULT,
        [
            "fluid.mu=2.0",
            "numerics.mesh=medium",
            "loading.omega='100 pi rad/s'",
            "coupling.tolerance=2.5e-5",
            "numerics.steps_per_cycle=72",
        ],
    )
    assert s.fluid.mu == 2.0 and s.numerics.mesh == "medium"
    assert s.loading.omega == pytest.approx(100 * math.pi)
    assert s.coupling.tolerance == 2.5e-5 and s.numerics.steps_per_cycle == 72


@pytest.mark.parametrize(
    "override, words",
    [
        ("tube.E=-1", ["tube.E", "-1", "(0, inf)"]),
        ("tube.nu=0.5", ["tube.nu", "(-1, 0.5)"]),
        ("matrix.nu=-1.2", ["matrix.nu", "(-1, 0.5)"]),
        ("fluid.mu=0", ["fluid.mu", "(0, inf)"]),
        ("loading.amplitude_ratio=0.01", ["loading.amplitude_ratio", "(-0.5, 0)"]),
        ("numerics.steps_per_cycle=3", ["numerics.steps_per_cycle", "[4, inf)"]),
        ("numerics.steps_per_cycle=4.5", ["numerics.steps_per_cycle", "integer"]),
        ("numerics.mesh=huge", ["numerics.mesh", "coarse, medium, fine"]),
        ("coupling.method=newton", ["coupling.method", "iqn-ils"]),
        ("coupling.convergence=l2", ["coupling.convergence", "relative, absolute"]),
        ("coupling.filter_limit=0", ["coupling.filter_limit", "(0, 1)"]),
        ("coupling.max_columns=0", ["coupling.max_columns", "[1, inf)"]),
        ("coupling.reuse_reset_factor=0.5", ["coupling.reuse_reset_factor", "[1, inf)"]),
        ("coupling.predictor_order=3", ["coupling.predictor_order", "[0, 2]"]),
        ("coupling.convergence='absolute'", ["coupling.absolute_tolerance", "> 0"]),
        ("fluid.viscosity=1", ["fluid.viscosity", "valid keys", "mu"]),
        ("solver.x=1", ["solver", "valid top-level keys"]),
        ("geometry.cell_height='2 inch'", ["geometry.cell_height", "inch", "mm"]),
        ("geometry.fluid_volume_fraction=0.8", ["tube_volume_fraction", "fluid_volume_fraction", "< 1"]),
    ],
)
def test_bad_input_names_key_value_and_range(override, words):
    with pytest.raises(SceneError) as err:
        load_scene(DEFAULT, [override])
    for w in words:
        assert w in str(err.value)


def test_malformed_override_and_missing_file():
    with pytest.raises(SceneError, match="key.path=value"):
        load_scene(DEFAULT, ["fluid.mu"])
    with pytest.raises(SceneError, match="does not exist"):
        load_scene("no/such/scene.toml")


def test_resolved_scene_round_trips(tmp_path):
    """The written scene holds every default and reloads to the same scene."""
    s = load_scene(DEFAULT, ["fluid.mu=1.25", "geometry.cavity_shape=rounded_slot"])
    path = write_scene(s, tmp_path / "scene.toml")
    text = path.read_text()
    assert "waist_ratio" in text and "max_iterations" in text
    assert load_scene(path) == s


def test_scene_from_dict_rejects_non_table_sections():
    with pytest.raises(SceneError, match="fluid must be a table"):
        scene_from_dict({"fluid": 3})


def test_coupling_name_choices_are_the_coupling_registries():
    """coupling.method and coupling.convergence accept exactly the registries' names
    (read from the registries, not written twice)."""
    from dataclasses import fields

    from orchestrator.coupling import ACCELERATORS, CONVERGENCE, QUANTITY_SETS
    from orchestrator.problem.fields import choices_of
    from orchestrator.problem.scene import CouplingConfig

    meta = {f.name: f.metadata for f in fields(CouplingConfig)}
    assert choices_of(meta["method"]) == tuple(ACCELERATORS)
    assert choices_of(meta["convergence"]) == tuple(CONVERGENCE)
    assert choices_of(meta["converge_on"]) == tuple(QUANTITY_SETS)
    ACCELERATORS["test-only"] = ACCELERATORS["aitken"]
    try:
        assert load_scene(DEFAULT, ["coupling.method='test-only'"]).coupling.method == "test-only"
    finally:
        del ACCELERATORS["test-only"]


def test_the_problem_package_does_not_import_coupling_at_import_time():
    import subprocess
    import sys

    code = (
        "import sys, orchestrator.problem.scene; "
        "print(any(m.startswith('orchestrator.coupling') for m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_every_coupling_key_reaches_the_coupling_options():
    """A non-default value for each [coupling] key, set in a scene, is what the run's
    options hold (coupling_options maps every key)."""
    from dataclasses import fields

    from orchestrator.coupling import coupling_options
    from orchestrator.problem.scene import CouplingConfig

    values = dict(
        method="aitken",
        convergence="relative",
        converge_on="all",
        relative_to="iterate",
        tolerance=3e-5,
        absolute_tolerance=2e-9,
        max_iterations=17,
        relaxation=0.25,
        reuse_steps=3,
        max_columns=20,
        filter_limit=1e-4,
        reuse_reset_factor=5.0,
        divergence_factor=1e3,
        predictor_order=1,
        inadmissible_strikes=2,
    )
    assert set(values) == {f.name for f in fields(CouplingConfig)}
    assert all(values[f.name] != f.default for f in fields(CouplingConfig))
    opts = coupling_options(load_scene(DEFAULT, [f"coupling.{k}={v!r}" for k, v in values.items()]))
    assert {k: getattr(opts, k) for k in values} == values
