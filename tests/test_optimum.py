"""``macfsi optimum``: the maximum of Sigma over omega*mu on the slice model, bad input.

The study uses the draft mesh with trilinear elements at 12 steps per cycle (one cycle),
a few seconds a point, two at a time: about 1 min on 2 cores, so it is ``slow`` (in the
default run, beside the other tests' processes, it slowed them several times over). The
search's own correctness is tested on closed forms in tests/test_maximum.py.
"""

import json
import math

import pytest

from orchestrator.problem.scene import load_scene
from orchestrator.workflows.cli import main
from orchestrator.workflows.optimum import REPORT_JSON, REPORT_MD, confirm_points, parse_range

FAST = [
    "numerics.fidelity=slice",
    "numerics.mesh=draft",
    "numerics.steps_per_cycle=12",
    "numerics.cycles=1.0",
    "numerics.tube_element=hex1",
    "numerics.matrix_element=hex1",
]


def args(*extra):
    return ["optimum", "cases/default.toml", *(a for kv in FAST for a in ("--set", kv)), *extra]


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """omega*mu over 30 pi ... 3000 pi Pa, 5 scan points, rtol 0.15 (a quick search)."""
    out = tmp_path_factory.mktemp("optimum")
    code = main(args("--out", str(out), "--range", "30 pi Pa,3000 pi Pa", "--rtol", "0.15", "--workers", "2"))
    return code, out, json.loads((out / REPORT_JSON).read_text())


@pytest.mark.slow
def test_the_search_reports_the_best_evaluated_point_and_every_run(study):
    code, out, report = study
    assert code == 0
    runs = report["evaluations"]
    finished = [e for e in runs if e["status"] == "finished"]
    best = max(finished, key=lambda e: e["sigma"])
    assert report["optimum"] == best["x"] and report["sigma"] == best["sigma"]
    assert report["status"] in ("interior", "closure", "at_upper", "at_lower")
    assert len(runs) == len({e["x"] for e in runs})  # no point run twice
    assert (out / REPORT_MD).read_text().startswith("# Optimum of Sigma over omega_mu")
    assert (out / "optimum.png").stat().st_size > 0
    if report["status"] == "interior":  # a maximum inside: both neighbours lower
        xs = sorted(e["x"] for e in finished)
        i = xs.index(best["x"])
        assert 0 < i < len(xs) - 1
        lo, hi = report["flat_range_1pct"]
        assert lo < best["x"] < hi


@pytest.mark.slow
def test_a_rerun_reuses_every_finished_run(study, capsys):
    _, out, report = study
    stamps = {p.name: p.stat().st_mtime for p in (out / "points").glob("*/summary.json")}
    assert main(args("--out", str(out), "--range", "30 pi Pa,3000 pi Pa", "--rtol", "0.15")) == 0
    again = json.loads((out / REPORT_JSON).read_text())
    assert again["optimum"] == report["optimum"]
    assert {p.name: p.stat().st_mtime for p in (out / "points").glob("*/summary.json")} == stamps


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--over", "numerics.mesh", "--range", "1,2"], "--over numerics.mesh: not a scalar scene key"),
        (["--over", "fluid.mu"], "--over fluid.mu: give --range LO,HI"),
        (["--range", "5 Pa"], "--range '5 Pa': give LO,HI"),
        (["--range", "200 pi Pa,10 pi Pa"], "need two finite numbers LO < HI"),
        (["--fidelity", "best"], "--fidelity 'best': valid: 3d, slice, auto"),
        (["--rtol", "2"], "--rtol 2: must lie in (0, 1)"),
    ],
)
def test_bad_input_is_one_line_before_any_run(tmp_path, capsys, extra, message):
    assert main(args("--out", str(tmp_path / "o"), *extra)) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("macfsi: ") and message in err and "\n" not in err
    assert not (tmp_path / "o" / "points").exists()


def test_ranges_take_units_through_the_scene():
    scene = load_scene("cases/default.toml")
    assert parse_range(scene, "omega_mu", "10 pi Pa,200 pi Pa") == pytest.approx(
        (10 * math.pi, 200 * math.pi)
    )
    assert parse_range(scene, "fluid.mu", "0.5 Pa s, 20") == pytest.approx((0.5, 20.0))
    assert parse_range(scene, "geometry.cavity_gap", "0.1 mm,0.3 mm") == pytest.approx((1e-4, 3e-4))


def test_the_3d_confirmation_brackets_the_optimum_by_the_flat_range_or_a_factor_1_5():
    from orchestrator.problem.maximum import MaximumResult

    narrow = MaximumResult("interior", 100.0, 0.8, (95.0, 105.0), None)
    assert confirm_points(narrow, log_search=True) == pytest.approx([100 / 1.5, 100, 150])
    wide = MaximumResult("interior", 100.0, 0.8, (40.0, 300.0), None)
    assert confirm_points(wide, log_search=True) == [40.0, 100.0, 300.0]
