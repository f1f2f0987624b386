"""``macfsi optimum``: the maximum of Sigma over omega*mu on the slice model, bad input,
and the 3D confirmation with converge's error estimate.

The study uses the draft mesh with trilinear elements at 12 steps per cycle (one cycle),
a few seconds a point, two at a time: about 1 min on 2 cores, so it is ``slow`` (in the
default run, beside the other tests' processes, it slowed them several times over). The
search's own correctness is tested on closed forms in tests/test_maximum.py.

The confirmation's error report is tested fast on fake runs (:func:`fake_evaluate` for the
search and the neighbours, :func:`fake_run_point` for the ladder's points: a Sigma of
closed form in omega*mu and in the mesh size, f = f0 - C (h / h_coarse)^2), against the
GCI computed by hand and by converge's estimator. The real 3D confirmation (a draft
search, four 3D runs: three on draft, one on coarse) is ``slow`` and ``openfoam``: 9 min 49 s
on 2 cores shared with another job.
"""

import dataclasses
import json
import math
from pathlib import Path

import pytest
from fast_settings import FAST_SLICE as FAST

from orchestrator.problem.richardson import estimate
from orchestrator.problem.scene import load_scene
from orchestrator.workflows.cli import main
from orchestrator.workflows.converge import MESH_ORDER, mesh_size
from orchestrator.workflows.optimum import (
    REPORT_JSON,
    REPORT_MD,
    confirm_points,
    default_confirm_levels,
    parse_range,
    scene_at,
)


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
        (
            ["--confirm-levels", "draft,coarse"],
            "--confirm-levels draft,coarse: only with --confirm (the levels of its 3D mesh ladder); "
            "valid: levels of draft, coarse, medium, fine, coarse to fine",
        ),
        (
            ["--confirm", "--confirm-levels", "coarse,ultra"],
            "--confirm-levels coarse,ultra: unknown level 'ultra'; valid: draft, coarse, medium, fine",
        ),
        (["--confirm", "--confirm-levels", "coarse"], "--confirm-levels coarse: at least 2 levels"),
        (
            ["--confirm", "--confirm-levels", "medium,coarse"],
            "--confirm-levels medium,coarse: give distinct levels coarse to fine (cells increasing), "
            "in the order draft, coarse, medium, fine",
        ),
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


def test_the_default_3d_ladder_is_the_scene_s_level_and_the_next_coarser():
    """draft has none coarser: draft and coarse."""
    assert default_confirm_levels("draft") == ("draft", "coarse")
    assert default_confirm_levels("coarse") == ("draft", "coarse")
    assert default_confirm_levels("medium") == ("coarse", "medium")
    assert default_confirm_levels("fine") == ("medium", "fine")


# ------------------------------------------------------------------ the 3D error, on fakes
X0 = 300 * math.pi  # Pa: where the fake Sigma peaks in omega*mu
F0_3D, C_MESH, SLICE_OFFSET = 0.60, 0.04, 0.01


def fake_sigma(scene) -> float:
    """Sigma of a fake model: a maximum at omega*mu = X0; the 3D model f0 - C (h / h_coarse)^p
    (exactly of converge's formal mesh order p), the slice model 0.01 above f0 on any level."""
    x = scene.fluid.mu * scene.loading.omega
    f0 = F0_3D - 0.02 * math.log(x / X0) ** 2
    if scene.numerics.fidelity == "slice":
        return f0 + SLICE_OFFSET
    h = mesh_size(scene, scene.numerics.mesh) / mesh_size(scene, "coarse")
    return f0 - C_MESH * h**MESH_ORDER


def fake_summary(scene) -> dict:
    return {"status": "finished", "efficiency": fake_sigma(scene), "closure_max": 0.5, "steps": 12}


def fake_run_point(scene, case_dir, resume):
    """The ladder's runner (in a sweep worker): writes the point's summary.json as a run would."""
    case = Path(case_dir)
    case.mkdir(parents=True, exist_ok=True)
    summary = fake_summary(scene)
    (case / "summary.json").write_text(json.dumps(summary))
    return {"status": "finished", "reason": "", "efficiency": summary["efficiency"], "wall_time_s": 0.0}


@pytest.fixture
def fake_runs(monkeypatch):
    """Every run faked: the search's and the neighbours' (optimum._evaluate, in this process
    with one worker; their scenes recorded) and the ladder's (converge's runner and its dry
    feasibility ramps)."""
    calls = []

    def evaluate(scene, case_dir):
        calls.append(scene)
        Path(case_dir).mkdir(parents=True, exist_ok=True)
        return fake_summary(scene)

    monkeypatch.setattr("orchestrator.workflows.optimum._evaluate", evaluate)
    monkeypatch.setattr("orchestrator.workflows.converge.run_point", fake_run_point)
    monkeypatch.setattr("orchestrator.workflows.converge.check_feasible", lambda points, error=None: None)
    return calls


def confirm_study(out, *extra):
    assert (
        main(args("--out", str(out), "--range", "30 pi Pa,3000 pi Pa", "--rtol", "0.15", "--confirm", *extra))
        == 0
    )
    return json.loads((out / REPORT_JSON).read_text())


def ladder_values(report, levels):
    """The fake 3D Sigma at the optimum on ``levels`` (finest first) and their mesh sizes."""
    base = load_scene("cases/default.toml", FAST)
    scenes = [scene_at(base, "omega_mu", report["optimum"], "3d", "x") for _ in levels]
    scenes = [
        dataclasses.replace(s, numerics=dataclasses.replace(s.numerics, mesh=lv))
        for s, lv in zip(scenes, levels)
    ]
    return [fake_sigma(s) for s in reversed(scenes)], [
        mesh_size(s, s.numerics.mesh) for s in reversed(scenes)
    ]


def test_two_levels_give_the_fallback_band_of_fs_3_with_the_formal_order(tmp_path, fake_runs):
    """A medium scene: the ladder is coarse, medium (the default), r = h_coarse / h_medium = 2,
    so converge's two-level rule gives U = 3 |f1 - f2| / (2^p - 1) and f_ext = f1 + (f1 - f2) /
    (2^p - 1) (= f0 for the fake: it is exactly of the formal order p). The middle confirmation point is the
    ladder's medium run: only the two neighbours run apart."""
    report = confirm_study(tmp_path / "o", "--set", "numerics.mesh=medium")
    err = report["confirm_3d_error"]
    (f1, f2), sizes = ladder_values(report, ["coarse", "medium"])
    assert sizes[1] / sizes[0] == pytest.approx(2.0, rel=1e-12)
    assert err["levels"] == ["coarse", "medium"] and err["steps_per_cycle"] == 12
    assert err["sigma_3d_per_level"] == pytest.approx({"medium": f1, "coarse": f2}, rel=1e-12)
    assert err["status"] == "two_levels" and err["rule"].startswith("two_levels: two levels only: Fs = 3")
    assert err["observed_order"] is None and err["order_used"] == MESH_ORDER and err["safety_factor"] == 3.0
    u = 3 * abs(f1 - f2) / (2**MESH_ORDER - 1)
    assert err["uncertainty"] == pytest.approx(u, rel=1e-9)
    assert err["extrapolated"] == pytest.approx(f1 + (f1 - f2) / (2**MESH_ORDER - 1), rel=1e-9)
    assert err["band"] == pytest.approx([f1 - u, f1 + u], rel=1e-9)
    ref = estimate([f1, f2], sizes, MESH_ORDER)  # converge's estimator on the same numbers
    assert (err["uncertainty"], err["extrapolated"]) == pytest.approx(
        (ref.uncertainty, ref.extrapolated), rel=1e-12
    )
    # the slice optimum: 0.01 + C 2^-p = 0.029 above the medium 3D value, inside U = 3 C 2^-p = 0.056
    assert err["reference_model"] == "slice" and err["reference_sigma"] == report["sigma"]
    assert err["difference"] == pytest.approx(report["sigma"] - f1, rel=1e-9)
    assert err["difference_from_extrapolated"] == pytest.approx(
        report["sigma"] - err["extrapolated"], rel=1e-9
    )
    assert err["inside_band"] is True
    middle = report["confirm_3d"][1]
    assert middle["id"] == "gci/points/medium-12" and middle["sigma"] == pytest.approx(f1, rel=1e-12)
    assert [s.numerics.fidelity for s in fake_runs].count("3d") == 2
    gci = tmp_path / "o" / "confirm" / "gci"
    for name in ("report.md", "report.json", "convergence.png", "results.csv"):
        assert (gci / name).stat().st_size > 0, name
    text = (tmp_path / "o" / REPORT_MD).read_text()
    assert "## 3D discretisation error at the optimum" in text and "inside the band: yes" in text


def test_three_levels_in_the_asymptotic_range_give_fs_1_25_with_the_observed_order(tmp_path, fake_runs):
    """coarse, medium, fine (r21 = h_medium / h_fine = 1.5, r32 = 2): the fake is exactly of
    the formal order p, so the observed order is p (inside converge's band), U = 1.25 |f1 - f2| /
    (1.5^p - 1) and f_ext = f0. The slice optimum, 0.01 + C 3^-p = 0.022 above the fine value,
    lies outside U = 0.015. The scene is on draft, which the ladder lacks: the middle point runs
    apart, with the neighbours. A rerun runs no ladder point again and reports the same."""
    out = tmp_path / "o"
    report = confirm_study(out, "--confirm-levels", "coarse,medium,fine")
    err = report["confirm_3d_error"]
    (f1, f2, f3), sizes = ladder_values(report, ["coarse", "medium", "fine"])
    assert err["status"] == "asymptotic" and err["finest_level"] == "fine"
    assert err["observed_order"] == pytest.approx(MESH_ORDER, rel=1e-9) and err["safety_factor"] == 1.25
    u = 1.25 * abs(f1 - f2) / (1.5**MESH_ORDER - 1)
    assert err["uncertainty"] == pytest.approx(u, rel=1e-9)
    assert err["band"] == pytest.approx([f1 - u, f1 + u], rel=1e-9)
    ref = estimate([f1, f2, f3], sizes, MESH_ORDER)
    assert (err["uncertainty"], err["extrapolated"]) == pytest.approx(
        (ref.uncertainty, ref.extrapolated), rel=1e-12
    )
    assert err["sigma_3d_finest"] == pytest.approx(f1, rel=1e-12)
    assert err["inside_band"] is False and abs(err["difference"]) > err["uncertainty"]
    assert report["confirm_3d"][1]["id"] == f"omega_mu_{report['optimum']:.6g}"
    assert [s.numerics.mesh for s in fake_runs if s.numerics.fidelity == "3d"] == ["draft"] * 3
    stamps = {
        p.parent.name: p.stat().st_mtime_ns
        for p in (out / "confirm" / "gci" / "points").glob("*/summary.json")
    }
    assert sorted(stamps) == ["coarse-12", "fine-12", "medium-12"]
    assert confirm_study(out, "--confirm-levels", "coarse,medium,fine")["confirm_3d_error"] == err
    assert {
        p.parent.name: p.stat().st_mtime_ns
        for p in (out / "confirm" / "gci" / "points").glob("*/summary.json")
    } == stamps


def test_a_ladder_of_another_optimum_in_the_directory_is_refused_before_any_3d_run(
    tmp_path, fake_runs, capsys
):
    out = tmp_path / "o"
    confirm_study(out, "--set", "numerics.mesh=medium")
    n3d = [s.numerics.fidelity for s in fake_runs].count("3d")
    code = main(
        args(
            "--out",
            str(out),
            "--range",
            "30 pi Pa,300 pi Pa",
            "--rtol",
            "0.15",
            "--confirm",
            "--set",
            "numerics.mesh=medium",
        )
    )
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert (
        err.startswith("macfsi: optimum: --confirm: ")
        and "was made by a different sweep" in err
        and "\n" not in err
    )
    assert [s.numerics.fidelity for s in fake_runs].count("3d") == n3d


# ------------------------------------------------------------------ the real 3D confirmation
@pytest.mark.slow
@pytest.mark.openfoam
def test_the_3d_confirmation_reports_the_ladder_s_band_at_the_optimum(tmp_path):
    """--confirm on draft over omega*mu = 30 pi ... 200 pi Pa, below where the draft runs
    close (about 360 pi Pa: there the search's best point is its closure limit, and the
    coarse 3D run at it closes, which leaves the ladder without an estimate), so the best
    point is the upper end. 3D runs at the two neighbours and the ladder draft, coarse at
    the optimum; draft is outside the refinement family, so converge takes its
    not_systematic fallback, Fs = 3 with the formal order 2 on r = (5208 / 816)^(1/3).
    The report carries the ladder's numbers as converge wrote them, and the middle
    confirmation point is the ladder's draft run."""
    out = tmp_path / "confirm"
    code = main(
        args(
            "--out",
            str(out),
            "--range",
            "30 pi Pa,200 pi Pa",
            "--rtol",
            "0.15",
            "--confirm",
            "--workers",
            "2",
        )
    )
    assert code == 0
    report = json.loads((out / REPORT_JSON).read_text())
    err = report["confirm_3d_error"]
    ladder = json.loads((out / "confirm" / "gci" / "report.json").read_text())
    mesh = ladder["quantities"]["efficiency"]["mesh"]
    assert err["levels"] == ["draft", "coarse"]
    assert err["status_per_level"] == {"draft": "finished", "coarse": "finished"}, report["confirm_3d"]
    assert err["status"] == mesh["status"] == "not_systematic"
    assert (err["extrapolated"], err["uncertainty"]) == (mesh["extrapolated"], mesh["uncertainty"])
    f1, f2 = err["sigma_3d_per_level"]["coarse"], err["sigma_3d_per_level"]["draft"]
    r = (5208 / 816) ** (1 / 3)
    assert err["uncertainty"] == pytest.approx(3 * abs(f1 - f2) / (r**2 - 1), rel=1e-12)
    lo, hi = err["band"]
    assert err["inside_band"] == (lo <= report["sigma"] <= hi)
    assert [e["status"] for e in report["confirm_3d"]] == ["finished"] * 3
    middle = report["confirm_3d"][1]
    assert middle["id"] == "gci/points/draft-12" and middle["sigma"] == f2
    text = (out / REPORT_MD).read_text()
    assert "## 3D discretisation error at the optimum" in text and "not_systematic" in text
