"""macfsi report: similarity metrics, verdicts, plots and the CLI on synthetic sweep directories.

No solver runs: each test writes a sweep directory the way orchestrator/sweep.py does
(results.csv with the grid keys and RESULT_TAIL, sweep.json with each point's resolved
scene, points/<id>/scene.toml and history.csv) from analytic curves, so the expected
metric of every comparison is known by hand.
"""

import csv
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest

from orchestrator.outputs.history import History
from orchestrator.outputs.layout import HISTORY_FILE
from orchestrator.problem.scene import Scene, scene_to_dict, write_scene
from orchestrator.workflows.cli import main
from orchestrator.workflows.report import (
    PV_TOLERANCE,
    SIGMA_TOLERANCE,
    build_report,
    compare_sigma_curves,
    format_report,
    relative_rms_difference,
    write_report,
)
from orchestrator.workflows.sweep import (
    POINTS_DIR,
    POINTS_FILE,
    RESULT_TAIL,
    RESULTS_FILE,
    SWEEP_RECORD,
    resolve_point,
)

PI = math.pi
#: Metrics of curves that agree exactly are ~ rounding of omega * mu (1e-16 relative).
EXACT = 1e-12
#: d(a, 1.05 a) = 0.05 / 1.025 for any a (RMS difference 0.05 rms(a), mean 1.025 a).
FIVE_PERCENT = 0.05 / 1.025


def sigma_of(omega_mu: float) -> float:
    """An analytic Sigma(omega mu) curve with a maximum near omega mu = 100 pi Pa."""
    x = omega_mu / (100 * PI)
    return 0.6 * x / (1 + x * x)


@dataclass
class Spec:
    params: dict[str, Any]  # grid keys as a sweep file writes them
    status: str = "finished"
    sigma: Callable[[Scene], float] | None = None  # default: sigma_of(omega * mu)
    history: Callable[[Scene], dict] | None = None
    reason: str = ""
    extra: dict = field(default_factory=dict)


def make_sweep(root, specs: list[Spec], record: bool = True):
    """A sweep directory as orchestrator.workflows.sweep writes it, with point ids p0000, p0001, ..."""
    keys = list(dict.fromkeys(k for s in specs for k in s.params))
    (root / POINTS_DIR).mkdir(parents=True)
    rows, scenes = [], {}
    for i, spec in enumerate(specs):
        pid = f"p{i:04d}"
        scene = resolve_point({}, spec.params, f"s-{pid}")
        d = scene_to_dict(scene)
        d.pop("name")
        scenes[pid] = d
        run = root / POINTS_DIR / pid
        run.mkdir()
        write_scene(scene, run / "scene.toml")
        if spec.sigma is not None:
            eff = spec.sigma(scene)
        else:
            eff = sigma_of(scene.loading.omega * scene.fluid.mu) if spec.status == "finished" else math.nan
        if spec.history is not None:
            columns = ("step", "t", "omega_t", "p_center", "v_exit")
            hist = History(run / HISTORY_FILE, columns)
            for row in zip(*(spec.history(scene)[c] for c in columns)):
                hist.append(dict(zip(columns, row)))
        rows.append(
            {
                "id": pid,
                **spec.params,
                "status": spec.status,
                "reason": spec.reason,
                "efficiency": eff,
                "steps": scene.n_steps,
                "wall_time_s": 1.0,
                **spec.extra,
            }
        )
    columns = ["id", *keys, *RESULT_TAIL]
    with open(root / RESULTS_FILE, "w", newline="") as fh:
        w = csv.DictWriter(fh, columns, lineterminator="\n", restval="nan")
        w.writeheader()
        w.writerows({c: (repr(v) if isinstance(v, float) else v) for c, v in r.items()} for r in rows)
    with open(root / POINTS_FILE, "w", newline="") as fh:
        w = csv.DictWriter(fh, ["id", *keys], lineterminator="\n", extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    if record:
        (root / SWEEP_RECORD).write_text(json.dumps({"points": scenes}, indent=1) + "\n")
    return root


OMEGAS = ("20 pi rad/s", "100 pi rad/s", "200 pi rad/s")
OMEGA_MUS = ("10 pi Pa", "50 pi Pa", "90 pi Pa", "200 pi Pa")


def similarity_specs(perturb_100pi: float = 0.0, amplitudes=(-0.0125,)) -> list[Spec]:
    """The reference's similarity study: the same omega*mu set at each of three omegas."""

    def sigma(scene):
        s = sigma_of(scene.loading.omega * scene.fluid.mu)
        return s * (1 + perturb_100pi) if math.isclose(scene.loading.omega, 100 * PI) else s

    return [
        Spec({"loading.amplitude_ratio": a, "loading.omega": w, "omega_mu": wm}, sigma=sigma)
        for a in amplitudes
        for w in OMEGAS
        for wm in OMEGA_MUS
    ]


# ---------------------------------------------------------------------- the metric
def test_metric_is_rms_difference_over_rms_of_the_mean():
    """d(a, b) = rms(a - b) / rms((a + b)/2): 0 for equal curves, 0.05/1.025 for a 5 %
    scaling (to 1e-12), inf when only the mean vanishes; unequal lengths are refused."""
    a = np.array([0.1, 0.4, -0.2, 0.3])
    assert relative_rms_difference(a, a) == 0.0
    assert relative_rms_difference(a, 1.05 * a) == pytest.approx(FIVE_PERCENT, abs=1e-12)
    assert relative_rms_difference([1.0, -1.0], [-1.0, 1.0]) == math.inf
    with pytest.raises(ValueError):
        relative_rms_difference(a, a[:3])


def test_sigma_curves_with_different_omega_mu_sets_are_compared_within_the_overlap():
    """Union of the two omega*mu sets inside the overlap, linear interpolation: a linear
    Sigma compares exactly; hand-computed: a = (0.1, 0.3) at (10, 30), b = 0.25 at 20 ->
    one common value 20, a(20) = 0.2, d = 0.05 / 0.225."""
    xa, xb = np.array([10.0, 30.0, 50.0]) * PI, np.array([20.0, 40.0, 60.0]) * PI
    x, a, b, d = compare_sigma_curves(xa, 1e-3 * xa + 0.1, xb, 1e-3 * xb + 0.1)
    np.testing.assert_allclose(x, np.array([20.0, 30.0, 40.0, 50.0]) * PI, rtol=1e-15)
    assert d < EXACT
    x, a, b, d = compare_sigma_curves(
        np.array([10.0, 30.0]), np.array([0.1, 0.3]), np.array([20.0]), np.array([0.25])
    )
    assert x.tolist() == [20.0] and d == pytest.approx(0.05 / 0.225, abs=1e-12)
    x, *_, d = compare_sigma_curves(np.array([1.0, 2.0]), np.ones(2), np.array([3.0, 4.0]), np.ones(2))
    assert x.size == 0 and math.isnan(d)


# ---------------------------------------------------------------------- Eq. 6
def test_sigma_a_function_of_omega_mu_only_holds(tmp_path):
    """Sigma = f(omega mu) exactly at 20, 100, 200 pi rad/s: three comparisons of the four
    common omega*mu values, each d < 1e-12; Eq. 6 holds at the 2 % default; Eqs. 7-8 are
    not tested (no scaled pair); the per-omega Sigma plot is written, the per-A/H one is not
    (one A/H); report.json and report.md are written."""
    out = make_sweep(tmp_path / "sw", similarity_specs())
    report, text = write_report(out)
    e6 = report["eq6"]
    assert [(c["omega_a"] / PI, c["omega_b"] / PI) for c in e6["comparisons"]] == pytest.approx(
        [(20, 100), (20, 200), (100, 200)]
    )
    for c in e6["comparisons"]:
        assert c["n"] == 4 and c["metric"] < EXACT and c["holds"]
        np.testing.assert_allclose(c["omega_mu"], [10 * PI, 50 * PI, 90 * PI, 200 * PI], rtol=1e-12)
    assert e6["verdict"] == "holds" and e6["tolerance"] == SIGMA_TOLERANCE == 0.02
    assert report["eq7_8"]["verdict"] == "not tested" and report["eq7_8"]["comparisons"] == []
    assert report["plot_files"] == ["report/sigma_by_omega.png"]
    assert (out / "report" / "sigma_by_omega.png").stat().st_size > 0
    assert json.loads((out / "report.json").read_text()) == report
    assert "**Eq. 6: holds**" in (out / "report.md").read_text() == text


def test_a_five_percent_departure_at_one_frequency_does_not_hold(tmp_path):
    """Sigma 5 % higher at 100 pi: d = 0.05/1.025 (to 1e-9) for both pairs with 100 pi,
    < 1e-12 for 20 pi vs 200 pi; Eq. 6 does not hold at 2 %, the worst d is reported."""
    out = make_sweep(tmp_path / "sw", similarity_specs(perturb_100pi=0.05))
    e6 = build_report(out, plots=False)["eq6"]
    metrics = [c["metric"] for c in e6["comparisons"]]
    assert metrics[0] == pytest.approx(FIVE_PERCENT, abs=1e-9)
    assert metrics[1] < EXACT
    assert metrics[2] == pytest.approx(FIVE_PERCENT, abs=1e-9)
    assert [c["holds"] for c in e6["comparisons"]] == [False, True, False]
    assert e6["verdict"] == "does not hold"
    assert e6["worst"] == pytest.approx(FIVE_PERCENT, abs=1e-9)


def test_points_are_compared_only_within_groups_of_equal_other_parameters(tmp_path):
    """Two A/H x three omegas, plus one point with doubled moduli and mu: Sigma curves are
    compared within each A/H only (2 x 3 comparisons, labelled by A/H); both Sigma plots
    are written, the per-omega one with a panel per A/H and three curves each, the per-A/H
    one with a panel per omega; the lone point (nothing to compare it with) is in no panel
    but is listed."""

    def sigma(scene):  # A/H changes Sigma: a comparison across A/H would not hold
        return sigma_of(scene.loading.omega * scene.fluid.mu) * (-scene.loading.amplitude_ratio / 0.01)

    specs = similarity_specs(amplitudes=(-0.005, -0.0125))
    specs.append(
        Spec(
            {
                "loading.amplitude_ratio": -0.005,
                "loading.omega": "20 pi rad/s",
                "omega_mu": "10 pi Pa",
                "scale": 2.0,
            }
        )
    )
    for s in specs:
        s.sigma = sigma
    report = build_report(make_sweep(tmp_path / "sw", specs))
    e6 = report["eq6"]
    assert [c["group"] for c in e6["comparisons"]] == ["E_tube = 2000 MPa, G = 10 MPa, A/H = -0.005"] * 3 + [
        "E_tube = 2000 MPa, G = 10 MPa, A/H = -0.0125"
    ] * 3
    assert report["points"][-1]["id"] == "p0024"
    plotted = {
        i
        for plot in report["plots"].values()
        for panel in plot["panels"]
        for c in panel["curves"]
        for i in c["ids"]
    }
    assert plotted == {f"p{i:04d}" for i in range(24)}
    assert e6["verdict"] == "holds" and e6["worst"] < EXACT
    by_omega, by_ah = report["plots"]["sigma_by_omega"], report["plots"]["sigma_by_amplitude"]
    assert [len(p["curves"]) for p in by_omega["panels"]] == [3, 3]
    assert [len(p["curves"]) for p in by_ah["panels"]] == [2, 2, 2]
    assert [c["label"] for c in by_ah["panels"][0]["curves"]] == ["A/H = -0.0125", "A/H = -0.005"]
    for name in ("sigma_by_omega", "sigma_by_amplitude"):
        assert (tmp_path / "sw" / "report" / f"{name}.png").exists()


def test_failed_and_closed_points_are_plotted_and_listed_but_not_in_the_metrics(tmp_path):
    """At 100 pi: a diverged point at omega mu = 150 pi with a (wrong) partial Sigma 0.9 and a
    closed point at 120 pi without Sigma. Both are in the plot data of their curve (the
    failed one at its partial value, the closed one at the bottom: sigma None), in
    report.json's points and counts and in report.md; the comparisons still have the four
    finished omega*mu values and d < 1e-12."""
    specs = similarity_specs() + [
        Spec(
            {"loading.omega": "100 pi rad/s", "omega_mu": "150 pi Pa"},
            status="diverged",
            sigma=lambda s: 0.9,
            reason="coupling failed in step 20",
        ),
        Spec(
            {"loading.omega": "100 pi rad/s", "omega_mu": "120 pi Pa"},
            status="closed",
            reason="side walls closed at the exit",
        ),
    ]
    for s in specs[-2:]:
        s.params = {"loading.amplitude_ratio": -0.0125, **s.params}
    out = make_sweep(tmp_path / "sw", specs)
    report, text = write_report(out)
    for c in report["eq6"]["comparisons"]:
        assert c["n"] == 4 and c["metric"] < EXACT
        assert "p0012" not in c["ids_a"] + c["ids_b"] and "p0013" not in c["ids_a"] + c["ids_b"]
    curve = report["plots"]["sigma_by_omega"]["panels"][0]["curves"][1]
    assert curve["label"] == "omega = 100π rad/s" and len(curve["ids"]) == 4
    assert [(m["id"], m["status"], m["sigma"]) for m in curve["failed"]] == [("p0012", "diverged", 0.9)]
    assert [(m["id"], m["status"], m["sigma"]) for m in curve["closed"]] == [("p0013", "closed", None)]
    assert curve["closed"][0]["omega_mu"] == pytest.approx(120 * PI, rel=1e-12)
    assert report["counts"] == {"finished": 12, "diverged": 1, "closed": 1}
    assert {p["id"]: p["status"] for p in report["points"]}["p0013"] == "closed"
    assert "| p0012 | diverged |" in text and "coupling failed in step 20" in text
    assert "| p0013 | closed |" in text
    assert (out / "report" / "sigma_by_omega.png").exists()


def test_scenes_come_from_each_points_scene_toml_without_sweep_json(tmp_path):
    """Without sweep.json the resolved scenes are read from points/<id>/scene.toml: same
    comparisons and metrics."""
    specs = similarity_specs(perturb_100pi=0.05)
    with_record = build_report(make_sweep(tmp_path / "a", specs), plots=False)
    without = build_report(make_sweep(tmp_path / "b", specs, record=False), plots=False)
    assert not (tmp_path / "b" / SWEEP_RECORD).exists()
    assert [c["metric"] for c in without["eq6"]["comparisons"]] == pytest.approx(
        [c["metric"] for c in with_record["eq6"]["comparisons"]], abs=1e-15
    )


# ---------------------------------------------------------------------- Eqs. 7-8
def scaled_history(p_factor: float = 1.0, v_factor: float = 1.0, transient: float = 0.0):
    """history of a run whose P/(omega mu) and V/(omega L_T) are analytic functions of
    omega t; the steady cycle's P and V are multiplied by the factors, the first half cycle
    (the transient, outside the steady cycle) by 1 + transient."""

    def history(scene):
        n, w = scene.n_steps, scene.loading.omega
        t = np.arange(n + 1) * scene.time_step
        wt = w * t
        p = w * scene.fluid.mu * (3.0 * np.sin(wt) + 0.5 * np.sin(2 * wt))
        v = w * scene.geometry.tube_half_length * (0.02 * np.sin(wt) - 0.004 * np.cos(wt))
        steady = t >= t[-1] - scene.period - 1e-9 * scene.period
        p = np.where(steady, p * p_factor, p * (1 + transient))
        v = np.where(steady, v * v_factor, v * (1 + transient))
        return {"step": np.arange(n + 1), "t": t, "omega_t": wt, "p_center": p, "v_exit": v}

    return history


def scaled_specs(run_b) -> list[Spec]:
    """The reference's scaling pair: A/H = -0.01, omega = 100 pi, E = 2000 / 1500 MPa,
    G = 10 / 7.5 MPa, mu = 1 / 0.75 Pa s (scale 1 and 0.75)."""
    base = {"loading.amplitude_ratio": -0.01, "loading.omega": "100 pi rad/s", "fluid.mu": 1.0}
    return [
        Spec(base | {"scale": 1.0}, history=scaled_history()),
        Spec(base | {"scale": 0.75}, history=run_b),
    ]


def test_a_scaled_pair_with_equal_normalised_responses_holds(tmp_path):
    """P/(omega mu) and V/(omega L_T) identical over the steady cycle (the transient half
    cycle differs by 50 %, and is left out): both d < 1e-12, Eqs. 7-8 hold at 2 %, the pair
    has scale 0.75 and 37 steady-cycle samples; its P/V plot is written; Eq. 6 is not
    tested (one frequency)."""
    out = make_sweep(tmp_path / "sw", scaled_specs(scaled_history(transient=0.5)))
    report, text = write_report(out)
    e7 = report["eq7_8"]
    (c,) = e7["comparisons"]
    assert (c["id_a"], c["id_b"], c["n"]) == ("p0000", "p0001", 37)
    assert c["scale"] == pytest.approx(0.75, rel=1e-12)
    assert c["metric_P"] < EXACT and c["metric_V"] < EXACT and c["holds"]
    assert e7["verdict"] == "holds" and e7["tolerance"] == PV_TOLERANCE == 0.02
    assert report["eq6"]["verdict"] == "not tested"
    assert "report/scaled_p0000_p0001.png" in report["plot_files"]
    assert (out / "report" / "scaled_p0000_p0001.png").stat().st_size > 0
    assert "**Eqs. 7-8: holds**" in text


def test_a_scaled_pair_with_five_percent_faster_exit_flow_does_not_hold(tmp_path):
    """V/(omega L_T) 5 % larger over the steady cycle of the scaled run: d_V = 0.05/1.025
    (to 1e-9), d_P < 1e-12; Eqs. 7-8 do not hold at 2 %, and hold with --tolerance 0.06."""
    out = make_sweep(tmp_path / "sw", scaled_specs(scaled_history(v_factor=1.05)))
    (c,) = build_report(out, plots=False)["eq7_8"]["comparisons"]
    assert c["metric_V"] == pytest.approx(FIVE_PERCENT, abs=1e-9) and c["metric_P"] < EXACT
    assert not c["holds"]
    assert build_report(out, plots=False)["eq7_8"]["verdict"] == "does not hold"
    assert build_report(out, tolerance=0.06, plots=False)["eq7_8"]["verdict"] == "holds"


def test_only_finished_points_form_scaled_pairs(tmp_path):
    """A closed scaled copy is not compared: no pair, Eqs. 7-8 not tested."""
    specs = scaled_specs(scaled_history())
    specs[1].status = "closed"
    report = build_report(make_sweep(tmp_path / "sw", specs), plots=False)
    assert report["eq7_8"]["comparisons"] == [] and report["eq7_8"]["verdict"] == "not tested"


# ---------------------------------------------------------------------- CLI
def test_cli_report_prints_the_tables_and_writes_the_files(tmp_path, capsys):
    """macfsi report DIR: exit 0, the tables on stdout; --tolerance 0.06 makes the 5 %
    departure hold and is recorded in report.json."""
    out = make_sweep(tmp_path / "sw", similarity_specs(perturb_100pi=0.05))
    assert main(["report", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "**Eq. 6: does not hold**" in printed and "tolerance 2 %" in printed
    assert (out / "report.md").exists() and (out / "report" / "sigma_by_omega.png").exists()
    assert main(["report", str(out), "--tolerance", "0.06"]) == 0
    saved = json.loads((out / "report.json").read_text())
    assert saved["eq6"]["verdict"] == "holds"
    assert saved["tolerances"] == {"sigma": 0.06, "pv": 0.06, "overridden": True}


def test_cli_report_without_results_csv_or_with_a_bad_tolerance_exits_2(tmp_path, capsys):
    assert main(["report", str(tmp_path)]) == 2
    assert "has no results.csv" in capsys.readouterr().err
    out = make_sweep(tmp_path / "sw", similarity_specs()[:2])
    assert main(["report", str(out), "--tolerance", "0"]) == 2
    assert "--tolerance = 0.0 must be a finite number > 0" in capsys.readouterr().err


def test_a_sweep_with_no_finished_row_yet_reports_nothing_tested(tmp_path, capsys):
    """results.csv with its header only (a sweep just started): exit 0, no plots, both
    claims not tested."""
    out = tmp_path / "sw"
    out.mkdir()
    (out / RESULTS_FILE).write_text(",".join(["id", *RESULT_TAIL]) + "\n")
    assert main(["report", str(out)]) == 0
    saved = json.loads((out / "report.json").read_text())
    assert (saved["eq6"]["verdict"], saved["eq7_8"]["verdict"]) == ("not tested", "not tested")
    assert saved["plot_files"] == [] and saved["points"] == []
    assert "**Eq. 6: not tested**" in capsys.readouterr().out


def test_scaled_pair_samples_without_pressure_are_left_out(tmp_path):
    """Empty p_center cells (as at step 0 of a real run) in the last 5 steady-cycle samples
    of one run: the pair is compared on the other 32 samples (d < 1e-12, holds, 5 left
    out); with every cell empty it is listed with the reason and Eqs. 7-8 are not tested."""

    def holes(n_empty):
        def history(scene):
            h = scaled_history()(scene)
            h["p_center"][len(h["t"]) - n_empty :] = np.nan
            return h

        return history

    (c,) = build_report(make_sweep(tmp_path / "a", scaled_specs(holes(5))), plots=False)["eq7_8"][
        "comparisons"
    ]
    assert (c["n"], c["n_missing"]) == (32, 5) and c["metric_P"] < EXACT and c["holds"]
    e7 = build_report(make_sweep(tmp_path / "b", scaled_specs(holes(55))), plots=False)["eq7_8"]
    (c,) = e7["comparisons"]
    assert "no steady-cycle sample" in c["error"] and e7["verdict"] == "not tested"


def test_each_curve_marks_its_maximum_and_where_closure_begins(tmp_path):
    """sigma_of peaks at 100 pi Pa: over 10, 50, 90, 200 pi its largest value is at 90 pi,
    inside the range. At 100 pi rad/s a run at 120 pi closed: that curve's closure limit;
    at 200 pi rad/s the points above 50 pi are dropped, so its maximum is at the end of
    what ran ("at the largest omega*mu")."""
    specs = [
        s
        for s in similarity_specs()
        if not (
            s.params["loading.omega"] == "200 pi rad/s" and s.params["omega_mu"] in ("90 pi Pa", "200 pi Pa")
        )
    ]
    specs.append(
        Spec({"loading.omega": "100 pi rad/s", "omega_mu": "120 pi Pa"}, status="closed", reason="closed")
    )
    for s in specs:
        s.params = {"loading.amplitude_ratio": -0.0125, **s.params}
    out = make_sweep(tmp_path / "sw", specs)
    report, text = write_report(out)
    curves = report["plots"]["sigma_by_omega"]["panels"][0]["curves"]
    tops = [(c["maximum"]["omega_mu"] / PI, c["maximum"]["where"]) for c in curves]
    assert tops == [
        (pytest.approx(90), "interior"),
        (pytest.approx(90), "interior"),
        (pytest.approx(50), "at the largest omega*mu"),
    ]
    assert [c["closure_limit"] for c in curves] == [None, pytest.approx(120 * PI), None]
    assert "## Maxima of Sigma(omega mu) and closure limits" in text
    assert "| sigma_by_omega | - | omega = 100π rad/s | 90 | 0.2983 | interior | 120 |" in text


def test_a_maximum_at_the_last_run_before_closure_is_at_closure():
    from orchestrator.workflows.report import curve_maximum

    assert curve_maximum([1.0, 2.0, 3.0], [0.1, 0.2, 0.3], closed=[4.0])["where"] == "at closure"
    assert curve_maximum([1.0, 2.0, 3.0], [0.3, 0.2, 0.1], closed=[])["where"] == "at the smallest omega*mu"
    assert curve_maximum([1.0, 2.0], [math.nan, math.nan], closed=[]) is None


def test_the_report_names_points_whose_start_up_transient_has_not_died_out(tmp_path):
    """Each point's Sigma change from the cycle a quarter period earlier (results.csv, from its
    summary.json) is a column of report.md; a point above CYCLE_CHANGE_WARNING is named under
    the table with the remedy, one below it is not."""
    from orchestrator.outputs.energy import CYCLE_CHANGE_WARNING

    specs = [
        Spec({"omega_mu": "90 pi Pa"}, extra={"efficiency_cycle_change": 3.3e-7}),
        Spec({"omega_mu": "1000 pi Pa"}, extra={"efficiency_cycle_change": 10 * CYCLE_CHANGE_WARNING}),
    ]
    report = build_report(make_sweep(tmp_path / "sw", specs), plots=False)
    assert [p["efficiency_cycle_change"] for p in report["points"]] == [3.3e-7, 1e-2]
    text = format_report(report)
    assert "| 3.3e-07 |" in text and "| 1.0e-02 |" in text
    assert "above 0.001 at 1 point(s) (p0001)" in text and "numerics.cycles" in text
