"""The dry cell (solid alone, cavity at zero pressure) through the reference load cycle."""

import numpy as np
import pytest

from orchestrator.outputs.energy import cycle_energy
from orchestrator.outputs.history import History
from orchestrator.problem.scene import load_scene
from orchestrator.workflows.cli import main


@pytest.fixture(scope="module")
def dry_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("dry")
    code = main(
        [
            "solid",
            "cases/default.toml",
            "--out",
            str(out),
            "--quiet",
            "--set",
            "numerics.mesh=draft",  # the outputs and the cycle; accuracy: bench/dry_section.py
            "--set",
            "numerics.steps_per_cycle=8",
            "--set",
            "numerics.cycles=1",
            "--set",
            "numerics.vtu_interval=4",
        ]
    )
    assert code == 0
    return out


def test_writes_history_scene_and_vtu_series(dry_run):
    assert (dry_run / "scene.toml").exists()
    assert (dry_run / "solid.pvd").exists()
    assert sorted(p.name for p in (dry_run / "solid").glob("*.vtu")) == [
        "step_00000.vtu",
        "step_00004.vtu",
        "step_00008.vtu",
    ]
    rows = History(dry_run / "history.csv", ["step"], resume=True).rows()
    assert [r["step"] for r in rows] == list(range(9))


def test_an_elastic_cell_dissipates_nothing(dry_run):
    """Quasi-static hyperelastic cycle: the loop retraces itself, so Sigma ~ 0 (Newton's
    stopping error: < 5e-9, measured 5.4e-10) and the stress returns to zero with the strain
    (to round-off, 1e-12 of its peak; measured 5e-15)."""
    h = History(dry_run / "history.csv", ["t", "strain", "stress_avg"], resume=True).arrays()
    scene = load_scene(dry_run / "scene.toml")
    ce = cycle_energy(h["t"], h["strain"], h["stress_avg"], scene.period)
    assert ce.energy_input > 0
    assert abs(ce.efficiency) < 5e-9
    assert abs(h["stress_avg"][-1]) < 1e-12 * np.abs(h["stress_avg"]).max()


def test_compression_squeezes_the_cavity(dry_run):
    """Stress is compressive (< 0) while compressed; cavity volume falls monotonically with
    |strain| over the loading half; the matrix stays nearly incompressible (|J - 1| < 5e-3;
    measured 2e-3)."""
    h = History(
        dry_run / "history.csv",
        ["strain", "stress_avg", "cavity_volume", "j_min_matrix", "j_max_matrix", "closure_mid"],
        resume=True,
    ).arrays()
    assert np.all(h["stress_avg"][1:-1] < 0)
    loading = slice(0, 5)
    assert np.all(np.diff(h["cavity_volume"][loading]) < 0)
    assert np.all(np.diff(h["closure_mid"][loading]) > 0)
    assert h["j_min_matrix"].min() > 0.995 and h["j_max_matrix"].max() < 1.005


def test_invalid_scene_exits_2_before_any_work(capsys):
    assert main(["solid", "cases/default.toml", "--out", "/nonexistent/x", "--set", "tube.nu=0.7"]) == 2
    assert "tube.nu = 0.7 is outside the valid range (-1, 0.5)" in capsys.readouterr().err
