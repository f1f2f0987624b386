"""Sweeps: grid expansion, derived keys, validation before any run, results.csv, reruns.

The runs use the draft mesh and a quarter cycle at 24 steps per cycle (6 steps, ~10 s a
point), so no point has a full cycle: efficiency is nan, recorded as such.
"""

import csv
import math
from pathlib import Path

import pytest

from orchestrator.cli import main
from orchestrator.sweep import SweepError, load_sweep, read_results, run_sweep

BASE = Path("cases/default.toml").resolve()
DRAFT = """
[set]
"numerics.mesh" = "draft"
"numerics.steps_per_cycle" = 24
"numerics.cycles" = 0.25
"numerics.vtu_interval" = 0
"""


def sweep_file(tmp_path, body, name="s.toml", draft=True):
    path = tmp_path / name
    path.write_text(f'base = "{BASE}"\n' + (DRAFT if draft else "") + body)
    return path


def test_example_sweep_file_is_valid():
    """cases/sweep_example.toml: 2 x 3 product, mu = omega_mu / omega at omega = 20 pi."""
    s = load_sweep("cases/sweep_example.toml")
    assert [p.id for p in s.points] == [f"p{i:04d}" for i in range(6)]
    assert [p.scene.fluid.mu for p in s.points[:3]] == pytest.approx([0.5, 4.5, 10.0])


def test_product_and_zip_expand_in_order(tmp_path):
    """product keys outermost (file order), zip rows innermost; set applies to all points."""
    s = load_sweep(sweep_file(tmp_path, """
[grid.product]
"loading.amplitude_ratio" = [-0.005, -0.01]
[grid.zip]
"fluid.mu" = [1.0, 2.0, 3.0]
"fluid.rho" = [900, 950, 1000]
"""))
    got = [(p.scene.loading.amplitude_ratio, p.scene.fluid.mu, p.scene.fluid.rho) for p in s.points]
    assert got == [(a, m, r) for a in (-0.005, -0.01) for m, r in ((1, 900), (2, 950), (3, 1000))]
    assert all(p.scene.numerics.mesh == "draft" for p in s.points)
    assert s.keys == ("loading.amplitude_ratio", "fluid.mu", "fluid.rho")


def test_derived_omega_mu_and_scale_give_mu_E_and_G(tmp_path):
    """omega_mu -> mu = omega_mu / omega at each point's omega; scale multiplies E, G and mu
    (after omega_mu); nothing runs."""
    s = load_sweep(sweep_file(tmp_path, """
[grid.zip]
"loading.omega" = ["20 pi rad/s", "100 pi rad/s", "100 pi rad/s"]
omega_mu = ["90 pi Pa", "90 pi Pa", 200.0]
scale = [1, 10, 0.5]
"""))
    mu = [p.scene.fluid.mu for p in s.points]
    assert mu == pytest.approx([4.5, 0.9 * 10, 200.0 / (100 * math.pi) * 0.5])
    assert [p.scene.tube.E for p in s.points] == pytest.approx([2e9, 2e10, 1e9])
    assert [p.scene.matrix.G for p in s.points] == pytest.approx([1e7, 1e8, 5e6])
    # Only scale: the base mu (4.5 Pa s) is scaled too; other keys are left alone.
    p = load_sweep(sweep_file(tmp_path, "[grid.product]\nscale = [3]\n")).points[0]
    assert (p.scene.fluid.mu, p.scene.tube.nu, p.scene.fluid.rho) == pytest.approx((13.5, 0.35, 970))


@pytest.mark.parametrize("body, words", [
    ('[grid.zip]\n"fluid.mu" = [1.0, -1]\n"fluid.rho" = [900, 900]\n',
     ["point p0001", "fluid.mu = -1.0", "outside the valid range"]),
    ('[grid.product]\nomega_mu = ["90 pi Pa", "-3 Pa"]\n', ["point p0001", "omega_mu = '-3 Pa'"]),
    ('[grid.product]\n"tube.colour" = [1]\n', ["point p0000", "unknown scene key tube.colour"]),
    ('[grid.zip]\n"fluid.mu" = [1.0, 2.0]\n"fluid.rho" = [900]\n', ["different lengths"]),
    ('[grid.product]\nomega_mu = [100]\n"fluid.mu" = [1.0]\n', ["omega_mu and fluid.mu"]),
])
def test_invalid_points_are_rejected_before_any_run(tmp_path, body, words):
    """An invalid value at one point stops the sweep before anything runs; the message
    names the point and the key; `macfsi sweep` exits 2 and makes no case directory."""
    path = sweep_file(tmp_path, body)
    with pytest.raises(SweepError) as err:
        load_sweep(path)
    for w in words:
        assert w in str(err.value)
    assert main(["sweep", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    assert not (tmp_path / "out").exists()


def test_scheduler_option_says_not_yet(tmp_path, capsys):
    """--scheduler (Dask) is not implemented: a clear error naming the option, exit 2."""
    path = sweep_file(tmp_path, "")
    assert main(["sweep", str(path), "--out", str(tmp_path / "o"), "--scheduler", "tcp://x:8786"]) == 2
    assert "--scheduler" in capsys.readouterr().err


# ---------------------------------------------------------------------- runs
openfoam = pytest.mark.openfoam


@pytest.fixture(scope="module")
def product_sweep(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sweep")
    path = sweep_file(tmp, '[grid.product]\n"fluid.mu" = [2.0, 4.5]\n')
    out = tmp / "out"
    assert main(["sweep", str(path), "--out", str(out), "--workers", "2", "--quiet"]) == 0
    return path, out


@openfoam
def test_two_point_sweep_runs_and_writes_results(product_sweep):
    """Both points finish in their own case directories; results.csv has one row each with
    its parameter, the figures (efficiency nan: no full cycle) and the wall time;
    points.csv lists the ids and parameters."""
    path, out = product_sweep
    rows = read_results(out)
    assert list(rows) == ["p0000", "p0001"]
    for pid, mu in (("p0000", "2.0"), ("p0001", "4.5")):
        row = rows[pid]
        assert row["fluid.mu"] == mu and row["status"] == "finished" and row["reason"] == ""
        assert row["efficiency"] == "nan" and row["steps"] == "6"
        assert float(row["mean_coupling_iterations"]) >= 1 and float(row["wall_time_s"]) > 0
        assert (out / "points" / pid / "summary.json").exists()
    with open(out / "points.csv") as fh:
        assert list(csv.reader(fh)) == [["id", "fluid.mu"], ["p0000", "2.0"], ["p0001", "4.5"]]


@openfoam
def test_rerun_skips_finished_points(product_sweep):
    """A rerun runs nothing: every point exactly once, results.csv unchanged."""
    path, out = product_sweep
    before = (out / "results.csv").read_text()
    outcome = run_sweep(load_sweep(path), out, workers=2, progress=False)
    assert outcome.ran == [] and outcome.skipped == ["p0000", "p0001"] and outcome.failed == []
    assert (out / "results.csv").read_text() == before


@openfoam
def test_rerun_into_a_directory_of_another_sweep_is_refused(product_sweep, tmp_path):
    """Point ids would name other points: a changed sweep file into the same DIR stops."""
    _, out = product_sweep
    other = sweep_file(tmp_path, '[grid.product]\n"fluid.mu" = [3.0, 4.5]\n')
    with pytest.raises(SweepError, match="point p0000 differs in fluid.mu"):
        run_sweep(load_sweep(other), out, progress=False)


@openfoam
def test_a_failing_point_is_recorded_and_the_sweep_goes_on(tmp_path):
    """coupling.max_iterations = 1 at one point (via zip) stops that run with status
    diverged; its row holds the reason, the other point finishes; exit status 1."""
    path = sweep_file(tmp_path, '[grid.zip]\n"coupling.max_iterations" = [1, 50]\n'
                                '"fluid.mu" = [4.5, 4.5]\n')
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out), "--workers", "2", "--quiet"]) == 1
    rows = read_results(out)
    assert rows["p0000"]["status"] == "diverged"
    assert "coupling failed in step 1" in rows["p0000"]["reason"]
    assert rows["p0001"]["status"] == "finished"


@openfoam
def test_a_killed_sweep_reruns_to_completion_with_every_point_once(tmp_path):
    """kill -9 of the whole sweep while its second point runs: results.csv is a consistent
    file with the first point; the rerun resumes the second from its checkpoint: both
    finished, one row each, the resumed history has steps 0..6 exactly once."""
    import json
    import os
    import signal
    import subprocess
    import sys
    import time

    import numpy as np

    from orchestrator.history import read_history

    path = sweep_file(tmp_path, '[grid.product]\n"fluid.mu" = [2.0, 4.5]\n')
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "orchestrator.cli", "sweep", str(path), "--out", str(out), "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    step_file = out / "points" / "p0001" / "checkpoint" / "step.json"
    deadline = time.time() + 120
    while time.time() < deadline:
        try:
            if json.loads(step_file.read_text())["step"] >= 2:
                break
        except (OSError, ValueError):
            pass
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert list(read_results(out)) == ["p0000"]
    assert main(["sweep", str(path), "--out", str(out), "--quiet"]) == 0
    lines = (out / "results.csv").read_text().splitlines()
    assert [line.split(",")[0] for line in lines] == ["id", "p0000", "p0001"]
    assert {r["status"] for r in read_results(out).values()} == {"finished"}
    h = read_history(out / "points" / "p0001" / "history.csv")
    np.testing.assert_array_equal(h["step"], np.arange(7))
