"""Every run's Sigma says how accurate its option was measured to be.

``bench/tradeoff.py --write-table`` writes the table; here a table of made-up numbers is
enough to specify the lookup: the option's row by model, mesh, steps, time scheme,
elements and (3D) coupling tolerance; the largest error over the measured scenes; and
whether the scene is one the numbers were measured for.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from orchestrator.problem import accuracy
from orchestrator.problem.accuracy import cell_keys, expected_error, omega_mu, option_key
from orchestrator.problem.scene import load_scene
from orchestrator.workflows.cli import main

SCENE = Path(__file__).resolve().parents[1] / "cases" / "default.toml"
DRAFT_SLICE = ["numerics.fidelity=slice", "numerics.mesh=draft", "numerics.steps_per_cycle=12"]


def make_table(*rows: dict) -> dict:
    """A table as tradeoff.py writes it, scenes at omega*mu = 10, 90 and 200 pi Pa."""
    base = load_scene(SCENE)
    scenes = {
        name: {
            "omega_mu": omega_mu(load_scene(SCENE, [f"fluid.mu={mu}"])),
            "reference": {"relative_uncertainty": u},
        }
        for name, mu, u in (("small", 0.5, 0.01), ("default", 4.5, 0.026), ("large", 10.0, 0.03))
    }
    return {"source": "test", "cell": cell_keys(base), "scenes": scenes, "options": list(rows)}


def row(label: str, errors: dict[str, float], *overrides: str) -> dict:
    key = option_key(load_scene(SCENE, list(overrides)))
    return {"label": label, **key, "errors": errors, "wall_s": {}}


SLICE = row("slice-draft-s12", {"small": 0.004, "default": -0.011, "large": 0.007}, *DRAFT_SLICE)
COARSE = row("3d-coarse-s36", {"default": -0.019, "large": -0.021})


def test_an_option_reads_its_largest_error_over_the_scenes_and_the_references_band():
    e = expected_error(load_scene(SCENE, DRAFT_SLICE), make_table(COARSE, SLICE))
    assert e is not None and e.option == "slice-draft-s12"
    assert e.sigma == 0.011 and e.per_scene == SLICE["errors"]
    assert e.reference_uncertainty == 0.03
    assert e.omega_mu_range == pytest.approx((10 * math.pi, 200 * math.pi))
    assert e.applies and e.why == ""


def test_the_3d_row_is_the_one_of_the_runs_coupling_tolerance():
    table = make_table(COARSE, SLICE)
    e = expected_error(load_scene(SCENE), table)
    assert e is not None and e.option == "3d-coarse-s36" and e.sigma == 0.021
    # the range is that of the scenes the row was measured at
    assert e.omega_mu_range == pytest.approx((90 * math.pi, 200 * math.pi))
    assert expected_error(load_scene(SCENE, ["coupling.tolerance=1e-3"]), table) is None


def test_an_unmeasured_option_or_no_table_has_no_expected_error():
    table = make_table(COARSE, SLICE)
    assert expected_error(load_scene(SCENE, ["numerics.steps_per_cycle=72"]), table) is None
    assert expected_error(load_scene(SCENE, [*DRAFT_SLICE, "numerics.time_scheme=euler"]), table) is None
    assert expected_error(load_scene(SCENE, [*DRAFT_SLICE, "numerics.tube_element=hexs2"]), table) is None
    assert expected_error(load_scene(SCENE), {}) is None


def test_another_cell_or_omega_mu_outside_the_range_is_reported_as_not_applying():
    table = make_table(COARSE, SLICE)
    e = expected_error(load_scene(SCENE, [*DRAFT_SLICE, "geometry.cavity_gap=0.15 mm"]), table)
    assert e is not None and not e.applies and "geometry.cavity_gap = 0.00015" in e.why
    e = expected_error(load_scene(SCENE, [*DRAFT_SLICE, "fluid.mu=20.0"]), table)
    assert e is not None and not e.applies and "omega*mu = 1257 Pa outside" in e.why
    # omega*mu is what counts, not mu: the same group at another frequency applies
    e = expected_error(load_scene(SCENE, [*DRAFT_SLICE, "loading.omega=10 pi rad/s", "fluid.mu=9.0"]), table)
    assert e is not None and e.applies


def test_a_run_records_and_prints_its_expected_error(tmp_path, monkeypatch, capsys):
    table = tmp_path / "model_errors.json"
    table.write_text(json.dumps(make_table(SLICE)))
    monkeypatch.setattr(accuracy, "TABLE_FILE", table)
    out = tmp_path / "run"
    assert (
        main(["run", str(SCENE), "--out", str(out), "--quiet", *sum((["--set", o] for o in DRAFT_SLICE), [])])
        == 0
    )
    summary = json.loads((out / "summary.json").read_text())
    assert summary["expected_error"]["option"] == "slice-draft-s12"
    assert summary["expected_error"]["sigma"] == 0.011 and summary["expected_error"]["applies"] is True
    assert "expected Sigma error 1.10% against the extrapolated 3D value" in capsys.readouterr().out

    out2 = tmp_path / "unmeasured"
    overrides = [*DRAFT_SLICE, "numerics.steps_per_cycle=16"]
    assert (
        main(["run", str(SCENE), "--out", str(out2), "--quiet", *sum((["--set", o] for o in overrides), [])])
        == 0
    )
    assert json.loads((out2 / "summary.json").read_text())["expected_error"] is None
    assert "expected Sigma error: not measured for this option" in capsys.readouterr().out


def test_the_packaged_table_if_present_is_one_the_lookup_reads():
    """The committed table (written by bench/tradeoff.py) has every field the lookup needs."""
    if not accuracy.TABLE_FILE.exists():
        pytest.skip("no table written yet")
    table = json.loads(accuracy.TABLE_FILE.read_text())
    assert set(table) >= {"source", "cell", "scenes", "options"}
    assert table["cell"].keys() == cell_keys(load_scene(SCENE)).keys()
    for option in table["options"]:
        assert set(option["errors"]) <= set(table["scenes"])
        assert set(option_key(load_scene(SCENE))) <= set(option)
