"""``macfsi converge``: the ladder, its bad options, a slice-model ladder run and resumed,
and the 3D ladder as a slow study.

The slice ladder is draft, coarse (meshes) x 6, 12, 24 steps per cycle with trilinear
sections: four runs, ~35 s on one core (the coarse section table is built once and
shared by the three coarse runs). draft is outside the refinement family, so its mesh
study is the two-level fallback; the time study has a constant ratio 2, where the
observed order is the closed form log2(e32 / e21).
"""

import csv
import json
import math

import pytest

from orchestrator.problem.mesh import LEVELS
from orchestrator.problem.scene import load_scene
from orchestrator.workflows.cli import main
from orchestrator.workflows.converge import (
    MESH_ORDER,
    build_ladder,
    mesh_size,
    outside_family,
    point_id,
)
from orchestrator.workflows.sweep import RESULTS_FILE, read_results

SCENE = "cases/default.toml"
HEX1 = ["--set", "numerics.tube_element=hex1", "--set", "numerics.matrix_element=hex1"]
SLICE_LADDER = ["--levels", "draft,coarse", "--steps", "6,12,24", "--fidelity", "slice", *HEX1]
FIGURES = ("efficiency", "max_p_center", "max_v_exit", "closure_mid", "closure_exit")


# ------------------------------------------------------------------ the ladder
def test_the_mesh_sizes_of_the_family_are_in_ratio_one_half_and_one_third():
    """coarse / medium / fine have 1x / 2x / 3x coarse's cells in every direction, so
    h = (V / N)^(1/3) halves and thirds (N: 2912 + 2296, x8, x27); draft is not one of them."""
    scene = load_scene(SCENE)
    h = {lv: mesh_size(scene, lv) for lv in LEVELS}
    assert h["coarse"] == pytest.approx((scene.model_volume / (2912 + 2296)) ** (1 / 3), rel=1e-12)
    assert h["coarse"] / h["medium"] == pytest.approx(2.0, rel=1e-12)
    assert h["coarse"] / h["fine"] == pytest.approx(3.0, rel=1e-12)
    assert outside_family(["coarse", "medium", "fine"]) == []
    assert outside_family(["draft", "coarse", "medium"]) == ["draft"]
    assert outside_family(["draft", "coarse"]) == ["draft"]


def test_the_formal_mesh_order_is_that_of_the_slots_re_entrant_corners():
    """An energy-like figure converges like h^(2 lambda) near a re-entrant corner, lambda the
    first root of Williams' symmetric eigen-equation sin(lambda a) = -lambda sin(a) of an
    elastic wedge of angle a = 3 pi / 2 (the solid around the slot's square corners)."""
    from scipy.optimize import brentq

    a = 1.5 * math.pi
    lam = brentq(lambda x: math.sin(x * a) + x * math.sin(a), 0.3, 0.9)
    assert lam == pytest.approx(0.5444837, abs=1e-7)
    assert MESH_ORDER == pytest.approx(2 * lam, abs=0.005)  # stated to two decimals


def test_the_default_ladder_shares_its_finest_point_and_runs_the_longest_first():
    """Five points; by cells x steps: fine-72 10.1e6, fine-36 5.1e6, medium-72 3.0e6,
    fine-18 2.5e6, coarse-72 0.37e6 (cells 5208 x 1, 8, 27)."""
    ladder = build_ladder(load_scene(SCENE))
    assert ladder.levels == ("coarse", "medium", "fine") and ladder.steps == (18, 36, 72)
    assert ladder.mesh_points == [("coarse", 72), ("medium", 72), ("fine", 72)]
    assert ladder.time_points == [("fine", 18), ("fine", 36), ("fine", 72)]
    assert ladder.points == [("fine", 72), ("fine", 36), ("medium", 72), ("fine", 18), ("coarse", 72)]
    assert ladder.model == "3d" and ladder.warnings == ()


def test_auto_is_resolved_once_for_the_whole_ladder_and_draft_is_warned_about():
    ladder = build_ladder(load_scene(SCENE, ["numerics.fidelity=auto"]), ["draft", "coarse"], [12, 24])
    assert ladder.model in ("3d", "slice")
    assert (
        len(ladder.warnings) == 1 and "draft is not in the refinement family of coarse" in ladder.warnings[0]
    )


# ------------------------------------------------------------------ bad options
def one_line_error(capsys) -> str:
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("macfsi: "), captured.err
    return lines[0]


@pytest.mark.parametrize(
    "options, message",
    [
        (
            ["--levels", "coarse,ultra"],
            "--levels coarse,ultra: unknown level 'ultra'; valid: draft, coarse, medium, fine",
        ),
        (["--levels", "coarse"], "--levels coarse: at least 2 levels are needed"),
        (["--levels", "medium,coarse"], "--levels medium,coarse: give distinct levels coarse to fine"),
        (["--levels", "coarse,coarse"], "--levels coarse,coarse: give distinct levels coarse to fine"),
        (["--steps", "36,18"], "--steps 36,18: give them strictly increasing"),
        (["--steps", "36,36"], "--steps 36,36: give them strictly increasing"),
        (["--steps", "2,4"], "--steps 2,4: steps per cycle must be integers >= 4"),
        (["--steps", "18,x"], "--steps 18,x: steps per cycle must be integers >= 4"),
        (["--fidelity", "auto"], "--fidelity auto: valid: 3d, slice"),
        (["--workers", "0"], "--workers 0: must be >= 1"),
        (
            ["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"],
            "give --workers N or --scheduler ADDRESS, not both",
        ),
        (["--set", "fluid.mu=-1"], "invalid scene: fluid.mu = -1"),
        (
            ["--set", "numerics.mesh=fine"],
            "--set numerics.mesh=fine: the ladder sets numerics.mesh; give --levels",
        ),
    ],
)
def test_bad_options_are_one_line_before_anything_is_written(tmp_path, capsys, options, message):
    out = tmp_path / "out"
    assert main(["converge", SCENE, "--out", str(out), *options]) == 2
    assert message in one_line_error(capsys)
    assert not out.exists()


# ------------------------------------------------------------------ a slice ladder
@pytest.fixture(scope="module")
def slice_ladder(tmp_path_factory):
    out = tmp_path_factory.mktemp("converge") / "ladder"
    assert main(["converge", SCENE, "--out", str(out), "--quiet", *SLICE_LADDER]) == 0
    return out


def summary(out, level, steps):
    return json.loads((out / "points" / point_id(level, steps) / "summary.json").read_text())


def test_the_slice_ladder_writes_its_report(slice_ladder):
    out = slice_ladder
    for name in ("report.md", "report.json", "convergence.png", RESULTS_FILE):
        assert (out / name).stat().st_size > 0, name
    rows = read_results(out)
    assert sorted(rows) == ["coarse-12", "coarse-24", "coarse-6", "draft-24"]
    assert {r["status"] for r in rows.values()} == {"finished"}
    text = (out / "report.md").read_text()
    assert "draft is not in the refinement family of coarse" in text
    assert "| Sigma | combined |" in text


def test_the_reported_orders_are_those_of_the_runs_summaries(slice_ladder):
    """Time (dt ratio 2): p = log2((f6 - f12) / (f12 - f24)) where the differences share a
    sign, else none. Mesh (draft, coarse: not one family): Fs = 3 with the formal order p on
    r = (5208 / 816)^(1/3) (cells of coarse / draft), U = 3 |f_coarse - f_draft| / (r^p - 1).
    Combined: U_mesh + U_time around the shared coarse-24 value."""
    out = slice_ladder
    report = json.loads((out / "report.json").read_text())
    assert report["model"] == "slice" and report["shared_point"] == "coarse-24"
    r = (5208 / 816) ** (1 / 3)
    for key in FIGURES:
        q = report["quantities"][key]
        f6, f12, f24 = (summary(out, "coarse", n)[key] for n in (6, 12, 24))
        e21, e32 = f12 - f24, f6 - f12
        expected = math.log2(e32 / e21) if e21 * e32 > 0 else None
        assert q["time"]["values"] == [f24, f12, f6], key
        if expected is None:
            assert q["time"]["observed_order"] is None and q["time"]["status"] == "oscillatory", key
        else:
            assert q["time"]["observed_order"] == pytest.approx(expected, rel=1e-12), key
        fine, draft = summary(out, "coarse", 24)[key], summary(out, "draft", 24)[key]
        mesh = q["mesh"]
        assert mesh["status"] == "not_systematic" and mesh["values"] == [fine, draft], key
        assert mesh["ratios"][0] == pytest.approx(r, rel=1e-12)
        assert mesh["uncertainty"] == pytest.approx(3 * abs(fine - draft) / (r**MESH_ORDER - 1), rel=1e-12), (
            key
        )
        combined = q["combined"]
        assert combined["value"] == fine
        assert combined["uncertainty"] == pytest.approx(
            mesh["uncertainty"] + q["time"]["uncertainty"], rel=1e-12
        )


def test_the_level_s_section_table_is_built_once(slice_ladder):
    """coarse-24 (the longest run, first) builds the coarse table; coarse-12 and coarse-6
    take it from the shared table cache and spend under a fifth of that on sections."""
    out = slice_ladder
    built = summary(out, "coarse", 24)["time_split_s"]["solid"]
    for steps in (6, 12):
        assert summary(out, "coarse", steps)["time_split_s"]["solid"] < 0.2 * built, steps


def test_a_rerun_resumes_and_runs_only_the_unfinished_point(slice_ladder, capsys):
    """As if the ladder had been killed while coarse-12 ran: its row removed from
    results.csv. The rerun runs it alone (from its checkpoint: its history keeps one row per
    step), leaves the other points' summaries untouched and reports the same numbers."""
    out = slice_ladder
    before = json.loads((out / "report.json").read_text())["quantities"]
    with open(out / RESULTS_FILE, newline="") as fh:
        rows = list(csv.DictReader(fh))
    with open(out / RESULTS_FILE, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(r for r in rows if r["id"] != "coarse-12")
    others = ("coarse-24", "coarse-6", "draft-24")
    stamps = {pid: (out / "points" / pid / "summary.json").stat().st_mtime_ns for pid in others}
    capsys.readouterr()
    assert main(["converge", SCENE, "--out", str(out), "--quiet", *SLICE_LADDER]) == 0
    assert "1 points run, 3 already finished, 0 not finished" in capsys.readouterr().out
    assert {pid: (out / "points" / pid / "summary.json").stat().st_mtime_ns for pid in others} == stamps
    history = (out / "points" / "coarse-12" / "history.csv").read_text().splitlines()
    assert len(history) == 1 + 1 + 18  # header, step 0, 1.5 cycles of 12 steps
    assert json.loads((out / "report.json").read_text())["quantities"] == before


def test_a_rerun_with_another_scene_into_the_same_directory_is_refused(slice_ladder, capsys):
    out = slice_ladder
    assert main(["converge", SCENE, "--out", str(out), *SLICE_LADDER, "--set", "fluid.mu=2.0"]) == 2
    assert "was made by a different sweep: point coarse-24 differs in fluid.mu" in one_line_error(capsys)


def test_one_steps_value_is_a_mesh_study_alone(tmp_path):
    """``--steps 12``: two levels at 12 steps per cycle, no time points and no time estimate;
    the mesh study falls back (two levels, draft outside the family) and says so."""
    out = tmp_path / "mesh_only"
    options = ["--levels", "draft,coarse", "--steps", "12", "--fidelity", "slice", *HEX1]
    assert main(["converge", SCENE, "--out", str(out), "--quiet", *options]) == 0
    assert sorted(read_results(out)) == ["coarse-12", "draft-12"]
    sigma = json.loads((out / "report.json").read_text())["quantities"]["efficiency"]
    assert sigma["time"] is None
    assert sigma["mesh"]["status"] != "asymptotic" and sigma["mesh"]["warning"]
    assert "no time study (one steps-per-cycle value)" in (out / "report.md").read_text()


# ------------------------------------------------------------------ the 3D ladder
@pytest.mark.slow
@pytest.mark.openfoam
def test_the_3d_ladder_of_the_default_scene_gives_sigma_within_one_percent(tmp_path):
    """The issue's target: the default scene's 3D Sigma with a combined mesh + time GCI of at
    most 1 %, both studies in the asymptotic range (coarse, medium, fine x 18, 36, 72 steps;
    the wall time is in the report)."""
    out = tmp_path / "ladder"
    assert main(["converge", SCENE, "--out", str(out), "--workers", "2", "--quiet"]) == 0
    report = json.loads((out / "report.json").read_text())
    sigma = report["quantities"]["efficiency"]
    assert sigma["mesh"]["status"] == "asymptotic", sigma["mesh"]["warning"]
    assert sigma["time"]["status"] == "asymptotic", sigma["time"]["warning"]
    assert sigma["combined"]["relative"] <= 0.01, sigma["combined"]
