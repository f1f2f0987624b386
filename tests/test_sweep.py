"""Sweeps: grid expansion, derived keys, validation before any run, results.csv, reruns,
the local process pool and a Dask cluster, the reference-study sweep files.

The runs use the draft mesh and a quarter cycle at 24 steps per cycle (6 steps, ~10 s a
point), so no point has a full cycle: efficiency is nan, recorded as such.
"""

import csv
import math
import re
import socket
import time
from pathlib import Path

import pytest

from orchestrator.workflows import sweep as sweep_module
from orchestrator.workflows.cli import main
from orchestrator.workflows.sweep import (
    FIGURES,
    SweepError,
    _point_lock,
    load_sweep,
    read_results,
    run_point,
    run_sweep,
)

BASE = Path("cases/default.toml").resolve()
DRAFT = """
[set]
"numerics.mesh" = "draft"
"numerics.steps_per_cycle" = 24
"numerics.cycles" = 0.25
"numerics.vtu_interval" = 0
# the sweep machinery, not the element: trilinear solids (6x cheaper)
"numerics.tube_element" = "hex1"
"numerics.matrix_element" = "hex1"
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
    s = load_sweep(
        sweep_file(
            tmp_path,
            """
[grid.product]
"loading.amplitude_ratio" = [-0.005, -0.01]
[grid.zip]
"fluid.mu" = [1.0, 2.0, 3.0]
"fluid.rho" = [900, 950, 1000]
""",
        )
    )
    got = [(p.scene.loading.amplitude_ratio, p.scene.fluid.mu, p.scene.fluid.rho) for p in s.points]
    assert got == [(a, m, r) for a in (-0.005, -0.01) for m, r in ((1, 900), (2, 950), (3, 1000))]
    assert all(p.scene.numerics.mesh == "draft" for p in s.points)
    assert s.keys == ("loading.amplitude_ratio", "fluid.mu", "fluid.rho")


def test_derived_omega_mu_and_scale_give_mu_E_and_G(tmp_path):
    """omega_mu -> mu = omega_mu / omega at each point's omega; scale multiplies E, G and mu
    (after omega_mu); nothing runs."""
    s = load_sweep(
        sweep_file(
            tmp_path,
            """
[grid.zip]
"loading.omega" = ["20 pi rad/s", "100 pi rad/s", "100 pi rad/s"]
omega_mu = ["90 pi Pa", "90 pi Pa", 200.0]
scale = [1, 10, 0.5]
""",
        )
    )
    mu = [p.scene.fluid.mu for p in s.points]
    assert mu == pytest.approx([4.5, 0.9 * 10, 200.0 / (100 * math.pi) * 0.5])
    assert [p.scene.tube.E for p in s.points] == pytest.approx([2e9, 2e10, 1e9])
    assert [p.scene.matrix.G for p in s.points] == pytest.approx([1e7, 1e8, 5e6])
    # Only scale: the base mu (4.5 Pa s) is scaled too; other keys are left alone.
    p = load_sweep(sweep_file(tmp_path, "[grid.product]\nscale = [3]\n")).points[0]
    assert (p.scene.fluid.mu, p.scene.tube.nu, p.scene.fluid.rho) == pytest.approx((13.5, 0.35, 970))


@pytest.mark.parametrize(
    "body, words",
    [
        (
            '[grid.zip]\n"fluid.mu" = [1.0, -1]\n"fluid.rho" = [900, 900]\n',
            ["point p0001", "fluid.mu = -1.0", "outside the valid range"],
        ),
        ('[grid.product]\nomega_mu = ["90 pi Pa", "-3 Pa"]\n', ["point p0001", "omega_mu = '-3 Pa'"]),
        ('[grid.product]\n"tube.colour" = [1]\n', ["point p0000", "unknown scene key tube.colour"]),
        ('[grid.zip]\n"fluid.mu" = [1.0, 2.0]\n"fluid.rho" = [900]\n', ["different lengths"]),
        ('[grid.product]\nomega_mu = [100]\n"fluid.mu" = [1.0]\n', ["omega_mu and fluid.mu"]),
    ],
)
def test_invalid_points_are_rejected_before_any_run(tmp_path, capsys, body, words):
    """An invalid value at one point stops the sweep before anything runs; the message
    names the point and the key; `macfsi sweep` exits 2 ("invalid sweep file") and makes
    no case directory."""
    path = sweep_file(tmp_path, body)
    with pytest.raises(SweepError) as err:
        load_sweep(path)
    for w in words:
        assert w in str(err.value)
    assert main(["sweep", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    assert capsys.readouterr().err.startswith("macfsi: invalid sweep file: ")
    assert not (tmp_path / "out").exists()


def test_reference_study_sweep_files_are_valid():
    """cases/similarity.toml: A/H = -0.0125, omega = 20, 100, 200 pi rad/s (outer) x the
    same five omega*mu = 10 ... 200 pi Pa at each (mu = omega_mu / omega), fidelity auto.
    cases/scaling_pair.toml: A/H = -0.01, omega = 100 pi; (E, G, mu) = (2000 MPa, 10 MPa,
    1 Pa s) and 0.75 times that, fidelity 3d. cases/efficiency_map.toml: A/H = -0.0025 ...
    -0.0150 (outer) x omega*mu = 10 pi ... 200 pi Pa in steps of 10 pi (the reference's
    grid) and on to 1000 pi Pa, past the maxima, at omega = 100 pi, fidelity auto. Values to
    1e-12 relative (units conversion only)."""
    pi, tol = math.pi, 1e-12
    s = load_sweep("cases/similarity.toml")
    assert len(s.points) == 15 and s.keys == ("loading.omega", "omega_mu")
    omegas = [p.scene.loading.omega for p in s.points]
    assert omegas == pytest.approx([w * pi for w in (20, 100, 200) for _ in range(5)], rel=tol)
    omega_mu = [p.scene.loading.omega * p.scene.fluid.mu for p in s.points]
    assert omega_mu == pytest.approx([m * pi for m in (10, 50, 90, 150, 200)] * 3, rel=tol)
    assert {(p.scene.loading.amplitude_ratio, p.scene.numerics.fidelity) for p in s.points} == {
        (-0.0125, "auto")
    }

    s = load_sweep("cases/scaling_pair.toml")
    got = [(p.scene.tube.E, p.scene.matrix.G, p.scene.fluid.mu) for p in s.points]
    assert got == [pytest.approx((2e9, 1e7, 1.0), rel=tol), pytest.approx((1.5e9, 7.5e6, 0.75), rel=tol)]
    for p in s.points:
        assert p.scene.loading.amplitude_ratio == -0.01 and p.scene.numerics.fidelity == "3d"
        assert p.scene.loading.omega == pytest.approx(100 * pi, rel=tol)

    s = load_sweep("cases/efficiency_map.toml")
    over = [10 * k for k in range(1, 21)] + [250, 300, 400, 500, 600, 800, 1000]
    assert len(s.points) == 6 * 27 and s.keys == ("loading.amplitude_ratio", "omega_mu")
    amps = [p.scene.loading.amplitude_ratio for p in s.points]
    assert amps == pytest.approx([-0.0025 * i for i in range(1, 7) for _ in over], rel=tol)
    omega_mu = [p.scene.loading.omega * p.scene.fluid.mu for p in s.points]
    assert omega_mu == pytest.approx([k * pi for k in over] * 6, rel=tol)
    assert [p.scene.loading.omega for p in s.points] == pytest.approx([100 * pi] * 162, rel=tol)
    assert {p.scene.numerics.fidelity for p in s.points} == {"auto"}


def unused_address():
    """tcp://127.0.0.1:PORT where nothing listens (a port just bound and released)."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return f"tcp://127.0.0.1:{sock.getsockname()[1]}"


def test_unreachable_scheduler_stops_the_sweep_before_any_point(tmp_path, monkeypatch, capsys):
    """Nothing listens at the scheduler address: SweepError naming the address once the
    connect timeout (1 s here) has passed, before any point runs or anything is written;
    `macfsi sweep --scheduler ADDRESS` exits 2 with the address on stderr, as a sweep
    error (not "invalid scene": the scene is fine)."""
    address = unused_address()
    s = load_sweep(sweep_file(tmp_path, '[grid.product]\n"fluid.mu" = [2.0, 4.5]\n'))
    calls = []
    start = time.perf_counter()
    with pytest.raises(SweepError, match=re.escape(address)) as err:
        run_sweep(
            s,
            tmp_path / "out",
            progress=False,
            runner=lambda *a: calls.append(a),
            scheduler=address,
            connect_timeout=1.0,
        )
    assert "cannot connect" in str(err.value) and time.perf_counter() - start < 10
    assert calls == [] and not (tmp_path / "out").exists()
    monkeypatch.setattr(sweep_module, "CONNECT_TIMEOUT_S", 1.0)
    path = sweep_file(tmp_path, "")
    assert main(["sweep", str(path), "--out", str(tmp_path / "o"), "--scheduler", address]) == 2
    err = capsys.readouterr().err
    assert address in err and "invalid scene" not in err
    assert err.splitlines()[-1].startswith(f"macfsi: sweep: --scheduler {address}: cannot connect")
    assert not (tmp_path / "o").exists()


def test_a_point_being_run_elsewhere_is_not_run_again(tmp_path):
    """While another process holds a point's lock (e.g. a Dask task of an interrupted sweep
    still running it), run_point does not touch its directory: status busy, naming it."""
    (tmp_path / "sweep.json").write_text("{}")
    case = tmp_path / "points" / "p0000"
    scene = load_sweep(sweep_file(tmp_path, "")).points[0].scene
    with _point_lock(case) as held:
        assert held
        row = run_point(scene, str(case), resume=False)
    assert row["status"] == "busy" and str(case) in row["reason"]
    assert not case.exists()


def test_a_worker_without_the_sweep_directory_records_an_error(tmp_path):
    """A worker that does not see OUT (no shared filesystem) runs nothing and says why."""
    case = tmp_path / "elsewhere" / "points" / "p0000"
    scene = load_sweep(sweep_file(tmp_path, "")).points[0].scene
    row = run_point(scene, str(case), resume=False)
    assert row["status"] == "error"
    assert "not visible" in row["reason"] and "shared by every worker" in row["reason"]
    assert not (tmp_path / "elsewhere").exists()
    assert all(math.isnan(row[k]) for k in FIGURES)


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
def test_dask_cluster_gives_the_results_of_the_process_pool(product_sweep, tmp_path):
    """The same sweep on a local Dask cluster (2 worker processes of 1 thread, reached by
    its address as `--scheduler` does) as on the process pool: both points finished, the
    same steps, the same figures and every history value of every step equal to 1e-9
    relative (the runs are deterministic: measured bit-identical); the workers run with
    OMP/MKL/OpenBLAS threads = 1. ~20 s on an idle 2-core machine."""
    import numpy as np
    from distributed import Client, LocalCluster

    from orchestrator.outputs.history import read_history

    path, pool_out = product_sweep
    out = tmp_path / "dask"
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        outcome = run_sweep(load_sweep(path), out, progress=False, scheduler=cluster.scheduler_address)
        with Client(cluster.scheduler_address, set_as_default=False) as client:
            env = client.run(lambda: [sweep_module.os.environ.get(v) for v in sweep_module.SINGLE_THREAD_ENV])
    assert sorted(outcome.ran) == ["p0000", "p0001"] and outcome.failed == []
    assert list(env.values()) == [["1"] * 3] * 2
    pool_rows, dask_rows = read_results(pool_out), read_results(out)
    assert list(dask_rows) == list(pool_rows) == ["p0000", "p0001"]
    for pid in pool_rows:
        a, b = pool_rows[pid], dask_rows[pid]
        assert (b["status"], b["steps"], b["fluid.mu"]) == (a["status"], a["steps"], a["fluid.mu"])
        for key in FIGURES:
            assert float(b[key]) == pytest.approx(float(a[key]), rel=1e-9, nan_ok=True), key
        ha = read_history(pool_out / "points" / pid / "history.csv")
        hb = read_history(out / "points" / pid / "history.csv")
        for key in ha:
            if key != "wall_time_s":
                np.testing.assert_allclose(hb[key], ha[key], rtol=1e-9, atol=0, err_msg=key)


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
    path = sweep_file(tmp_path, '[grid.zip]\n"coupling.max_iterations" = [1, 50]\n"fluid.mu" = [4.5, 4.5]\n')
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out), "--workers", "2", "--quiet"]) == 1
    rows = read_results(out)
    assert rows["p0000"]["status"] == "diverged"
    assert "coupling failed in step 1" in rows["p0000"]["reason"]
    assert rows["p0001"]["status"] == "finished"


@openfoam
def test_a_killed_sweep_reruns_to_completion_with_every_point_once(tmp_path):
    """kill -9 of the whole sweep while its second point runs (checked: the sweep is still
    running and the point's checkpoint is at step 2..5 of 6 at the kill, else the test
    fails): results.csv is a consistent file with the first point; the rerun resumes the
    second from its checkpoint (the rows written before the kill are kept as they were,
    wall times included): both finished, one row each, steps 0..6 exactly once."""
    import json
    import os
    import signal
    import subprocess
    import sys
    import time

    import numpy as np

    from orchestrator.outputs.history import read_history

    path = sweep_file(tmp_path, '[grid.product]\n"fluid.mu" = [2.0, 4.5]\n')
    out = tmp_path / "out"
    cmd = [
        sys.executable,
        "-m",
        "orchestrator.workflows.cli",
        "sweep",
        str(path),
        "--out",
        str(out),
        "--quiet",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    step_file = out / "points" / "p0001" / "checkpoint" / "step.json"

    def checkpoint_step():
        try:
            return json.loads(step_file.read_text())["step"]
        except (OSError, ValueError):
            return None

    deadline = time.monotonic() + 600
    while proc.poll() is None and time.monotonic() < deadline:
        if (checkpoint_step() or 0) >= 2:
            break
        time.sleep(0.05)
    running = proc.poll() is None
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert running, f"the sweep ended (exit {proc.returncode}) before it could be killed"
    at_kill = checkpoint_step()
    assert at_kill is not None and 2 <= at_kill < 6, f"checkpoint at step {at_kill}: not mid-run"
    history = out / "points" / "p0001" / "history.csv"
    lines = history.read_text().splitlines()[: at_kill + 2]  # header + steps 0..at_kill
    kept = {
        k: np.array([float(r[k]) if r[k] else np.nan for r in csv.DictReader(lines)])
        for k in lines[0].split(",")
    }
    assert list(read_results(out)) == ["p0000"]
    assert main(["sweep", str(path), "--out", str(out), "--quiet"]) == 0
    lines = (out / "results.csv").read_text().splitlines()
    assert [line.split(",")[0] for line in lines] == ["id", "p0000", "p0001"]
    assert {r["status"] for r in read_results(out).values()} == {"finished"}
    h = read_history(history)
    np.testing.assert_array_equal(h["step"], np.arange(7))
    for key, before in kept.items():  # kept, not recomputed: equal wall times too
        np.testing.assert_array_equal(h[key][: len(before)], before, err_msg=key)


def test_a_points_loop_is_drawn_only_when_asked(tmp_path):
    """A sweep point writes history.csv (its loop) but no hysteresis.png, which took a third
    of a slice point with a cached table; `macfsi sweep --loops` draws it, with the same
    results."""
    body = (
        '[set]\n"numerics.mesh" = "draft"\n"numerics.fidelity" = "slice"\n'
        '"numerics.steps_per_cycle" = 12\n"numerics.cycles" = 1\n'
        '"numerics.tube_element" = "hex1"\n"numerics.matrix_element" = "hex1"\n'
        '[grid.product]\n"fluid.mu" = [4.5]\n'
    )
    path = sweep_file(tmp_path, body, draft=False)
    plain, loops = tmp_path / "plain", tmp_path / "loops"
    assert main(["sweep", str(path), "--out", str(plain), "--quiet"]) == 0
    assert main(["sweep", str(path), "--out", str(loops), "--quiet", "--loops"]) == 0
    assert (plain / "points" / "p0000" / "history.csv").exists()
    assert not (plain / "points" / "p0000" / "hysteresis.png").exists()
    assert (loops / "points" / "p0000" / "hysteresis.png").stat().st_size > 0
    a, b = read_results(plain)["p0000"], read_results(loops)["p0000"]
    assert a["status"] == b["status"] == "finished"
    assert a["efficiency"] == b["efficiency"] != "nan"


def _children(pid: int) -> list[int]:
    """The live child processes of ``pid`` (from /proc)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_sigterm_stops_the_sweep_and_its_workers_as_ctrl_c_does(tmp_path):
    """``kill PID`` (SIGTERM, as a batch system stops a job) of a sweep running two points on
    two workers: the sweep says where its results are and exits 130 (as after Ctrl-C), and
    its worker processes are gone too, not left running the points unattended; a rerun
    finishes both."""
    import json
    import signal
    import subprocess
    import sys

    path = sweep_file(tmp_path, '[grid.product]\n"fluid.mu" = [2.0, 4.5]\n')
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "orchestrator.workflows.cli", "sweep", str(path), "--out", str(out)]
    proc = subprocess.Popen(
        [*cmd, "--quiet", "--workers", "2"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )

    def started(pid: str) -> bool:
        try:
            return json.loads((out / "points" / pid / "checkpoint" / "step.json").read_text())["step"] >= 1
        except (OSError, ValueError):
            return False

    deadline = time.monotonic() + 600
    while proc.poll() is None and time.monotonic() < deadline and not (started("p0000") and started("p0001")):
        time.sleep(0.05)
    workers = _children(proc.pid)
    assert proc.poll() is None and workers, "the sweep ended before both points were running"
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err[-2000:]
    assert f"macfsi: sweep interrupted; {out / 'results.csv'} holds the points done so far" in err
    deadline = time.monotonic() + 30
    while any(_alive(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not [w for w in workers if _alive(w)], "worker processes outlived the sweep"
    assert main(["sweep", str(path), "--out", str(out), "--quiet"]) == 0
    assert {r["status"] for r in read_results(out).values()} == {"finished"}


def test_a_directory_from_before_a_key_existed_is_continued_with_the_keys_value(tmp_path, caplog):
    """A sweep directory written by a macfsi without ``coupling.relative_to`` (its record
    lacks the key) is the same sweep: the rerun goes on, says which key its points continue
    with and its value, and records it; a key whose value differs is still refused."""
    import json
    import logging

    from orchestrator.workflows.sweep import SWEEP_RECORD, _check_directory

    sweep = load_sweep(sweep_file(tmp_path, '[grid.product]\n"fluid.mu" = [2.0, 4.5]\n'))
    out = tmp_path / "out"
    out.mkdir()
    _check_directory(sweep, out)
    record = json.loads((out / SWEEP_RECORD).read_text())
    for scene in record["points"].values():
        del scene["coupling"]["relative_to"]
    (out / SWEEP_RECORD).write_text(json.dumps(record))
    with caplog.at_level(logging.WARNING, logger="orchestrator.workflows.sweep"):
        _check_directory(sweep, out)
    assert f"{out} was made before macfsi had coupling.relative_to: its points continue with " in caplog.text
    assert "coupling.relative_to = 'peak'" in caplog.text
    assert all(
        "relative_to" in s["coupling"]
        for s in json.loads((out / SWEEP_RECORD).read_text())["points"].values()
    )
    record["points"]["p0000"]["fluid"]["mu"] = 3.0
    (out / SWEEP_RECORD).write_text(json.dumps(record))
    with pytest.raises(SweepError, match="point p0000 differs in fluid.mu"):
        _check_directory(sweep, out)


def test_a_directory_with_points_the_sweep_lacks_is_another_sweep(tmp_path):
    """A DIR made by a sweep of three points, rerun with two of them: its third point's id
    would be left to a result no sweep file names, so the rerun is refused (naming it)."""
    from orchestrator.workflows.sweep import _check_directory

    out = tmp_path / "out"
    out.mkdir()
    _check_directory(load_sweep(sweep_file(tmp_path, '[grid.product]\n"fluid.mu" = [2.0, 4.5, 6.0]\n')), out)
    fewer = load_sweep(sweep_file(tmp_path, '[grid.product]\n"fluid.mu" = [2.0, 4.5]\n'))
    with pytest.raises(SweepError, match=r"it has points \['p0002'\]"):
        _check_directory(fewer, out)
