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


@pytest.mark.parametrize("text, dim, si", [
    ("2 mm", "m", 2e-3), ("2000 MPa", "Pa", 2e9), ("20 pi rad/s", "rad/s", 20 * math.pi),
    ("4.5 Pa s", "Pa s", 4.5), ("10 Hz", "rad/s", 20 * math.pi), (3.0, "m", 3.0),
    ("pi rad/s", "rad/s", math.pi),
])
def test_units_convert_to_si(text, dim, si):
    assert to_si(text, dim) == pytest.approx(si)


def test_overrides_are_typed_and_win_over_the_file():
    s = load_scene(DEFAULT, ["fluid.mu=2.0", "numerics.mesh=medium", "loading.omega='100 pi rad/s'",
                             "coupling.tolerance=2.5e-5", "numerics.steps_per_cycle=72"])
    assert s.fluid.mu == 2.0 and s.numerics.mesh == "medium"
    assert s.loading.omega == pytest.approx(100 * math.pi)
    assert s.coupling.tolerance == 2.5e-5 and s.numerics.steps_per_cycle == 72


@pytest.mark.parametrize("override, words", [
    ("tube.E=-1", ["tube.E", "-1", "(0, inf)"]),
    ("tube.nu=0.5", ["tube.nu", "(-1, 0.5)"]),
    ("matrix.nu=-1.2", ["matrix.nu", "(-1, 0.5)"]),
    ("fluid.mu=0", ["fluid.mu", "(0, inf)"]),
    ("loading.amplitude_ratio=0.01", ["loading.amplitude_ratio", "(-0.5, 0)"]),
    ("numerics.steps_per_cycle=3", ["numerics.steps_per_cycle", "[4, inf)"]),
    ("numerics.steps_per_cycle=4.5", ["numerics.steps_per_cycle", "integer"]),
    ("numerics.mesh=huge", ["numerics.mesh", "coarse, medium, fine"]),
    ("coupling.method=newton", ["coupling.method", "iqn-ils"]),
    ("fluid.viscosity=1", ["fluid.viscosity", "valid keys", "mu"]),
    ("solver.x=1", ["solver", "valid top-level keys"]),
    ("geometry.cell_height='2 inch'", ["geometry.cell_height", "inch", "mm"]),
    ("geometry.fluid_volume_fraction=0.8", ["tube_volume_fraction", "fluid_volume_fraction", "< 1"]),
])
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
