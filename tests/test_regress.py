"""``macfsi regress``: the shipped set, its validation, and proof that it catches a change.

The proofs run small sets written into tmp_path (a slice case and a 3D case on the draft
mesh with trilinear elements, a few steps each): a baseline is written, then the same code
passes, 2 threads per run pass against a 1-thread baseline, and a 0.5 % change of a
material constant or of the fluid's traction on the solid fails, naming the quantities.
"""

import dataclasses
import json
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from orchestrator.problem.scene import SceneError
from orchestrator.workflows.cli import main
from orchestrator.workflows.regress import (
    BASELINE_FILE,
    KINDS,
    REPORT_MD,
    REPORT_XML,
    CaseRunner,
    RegressError,
    load_set,
    regress,
)

SHIPPED = Path("cases/regression")
PERTURBATION = 1.005

SLICE_CASE = """name = "{name}"
[numerics]
fidelity = "slice"
mesh = "draft"
steps_per_cycle = 12
cycles = 1.0
tube_element = "hex1"
matrix_element = "hex1"
"""
FSI_CASE = """name = "{name}"
[numerics]
mesh = "draft"
steps_per_cycle = 24
cycles = 0.125
tube_element = "hex1"
matrix_element = "hex1"
"""
MANIFEST = """
[tolerances.measured]
summary = {tol}
history = {tol}
fields = {tol}
reason = "test"
"""


def write_set(tmp_path, cases, tol=1e-6):
    """A regression set in tmp_path/set: ``cases`` = {name: (scene text, extra manifest lines)}."""
    root = tmp_path / "set"
    root.mkdir(parents=True)
    text = MANIFEST.format(tol=tol)
    for name, (scene, extra) in cases.items():
        (root / f"{name}.toml").write_text(scene.format(name=name))
        text += f'\n[cases.{name}]\ntolerance = "measured"\n{extra}\n'
    (root / "regression.toml").write_text(text)
    return load_set(root)


@dataclasses.dataclass(frozen=True)
class Perturbed:
    """A regress runner that changes the code under test in the worker: ``material``
    stiffens the matrix by PERTURBATION, ``traction`` scales the fluid's loads on the solid."""

    inner: CaseRunner
    what: str

    def __call__(self, scene, case_dir, resume):
        if self.what == "material":
            scene = dataclasses.replace(
                scene, matrix=dataclasses.replace(scene.matrix, G=scene.matrix.G * PERTURBATION)
            )
        elif self.what == "traction":
            from orchestrator.models.foam_fluid import FoamFluid

            step = FoamFluid.step

            def scaled(fluid, *args, **kwargs):
                loads = step(fluid, *args, **kwargs)
                face = None if loads.face_forces is None else loads.face_forces * PERTURBATION
                return dataclasses.replace(loads, forces=loads.forces * PERTURBATION, face_forces=face)

            FoamFluid.step = scaled  # this worker process only
        return self.inner(scene, case_dir, resume)


# ---------------------------------------------------------------------- the shipped set
def test_the_shipped_set_covers_what_a_regression_must_guard():
    """6-10 cases: both models, the dry cell, small and large omega*mu, a closure stop, a
    non-default cavity, the dynamic solid and a resumed run; a cheap CI part of both models."""
    rset = load_set(SHIPPED)
    cases = {c.name: c for c in rset.cases}
    assert 6 <= len(cases) <= 10
    scenes = [c.scene for c in rset.cases]
    runs = [c for c in rset.cases if c.kind != "solid"]
    assert {c.scene.numerics.fidelity for c in runs} == {"3d", "slice"}
    assert any(c.kind == "solid" for c in rset.cases)
    omega_mu = sorted(s.loading.omega * s.fluid.mu for s in scenes)
    assert omega_mu[0] <= 10 * np.pi * 1.0001 and omega_mu[-1] >= 200 * np.pi * 0.9999
    assert any(s.geometry.cavity_shape != "slot" for s in scenes)
    assert any(s.numerics.solid_dynamics == "dynamic" for s in scenes)
    assert any(c.kind == "resume" for c in rset.cases)
    ci = [c for c in rset.cases if c.ci]
    assert {c.scene.numerics.fidelity for c in ci if c.kind == "run"} == {"3d", "slice"}


def test_every_shipped_case_has_a_baseline_with_its_provenance():
    rset = load_set(SHIPPED)
    for case in rset.cases:
        record = json.loads((rset.baselines / case.name / BASELINE_FILE).read_text())
        origin = record["provenance"]
        assert len(origin["git_commit"]) >= 40, case.name
        assert origin["openfoam"].startswith("1912"), case.name
        assert {"numpy", "scipy", "scikit-fem", "fieldcompare"} <= set(origin["packages"])
        assert record["summary"]["status"] in ("finished", "closed"), case.name
        for step in case.field_steps:
            assert (rset.baselines / case.name / "fields" / f"step_{step:05d}_solid.vtu").exists()


def test_every_tolerance_says_what_measurement_it_comes_from():
    for case in load_set(SHIPPED).cases:
        assert "bench/regression_spread.py" in case.tolerance.reason, case.tolerance.name


# ---------------------------------------------------------------------- validation
@pytest.mark.parametrize(
    "extra, message",
    [
        ('kind = "twice"', f"kind = 'twice'; valid: {', '.join(KINDS)}"),
        ("fields = [99]", "fields: steps [99] lie past the scene's 12 steps"),
        ("fields = [-1]", "fields = [-1] must be a list of step numbers >= 0"),
    ],
)
def test_a_bad_case_entry_is_refused_naming_it(tmp_path, extra, message):
    with pytest.raises(RegressError, match=r"cases\.a") as err:
        write_set(tmp_path, {"a": (SLICE_CASE, extra)})
    assert message in str(err.value)


def test_a_bad_tolerance_or_scene_is_refused_before_anything_runs(tmp_path):
    with pytest.raises(RegressError, match=r"tolerances\.measured\.summary = 2 must be a number in \[0, 1\)"):
        write_set(tmp_path / "a", {"a": (SLICE_CASE, "")}, tol=2)
    bad = SLICE_CASE.replace('mesh = "draft"', 'mesh = "huge"')
    with pytest.raises(SceneError, match="regression case b .*numerics.mesh"):
        write_set(tmp_path / "b", {"b": (bad, "")})


def test_an_unknown_case_name_is_a_one_line_error(tmp_path, capsys):
    write_set(tmp_path, {"a": (SLICE_CASE, "")})
    assert main(["regress", "nope", "--suite", str(tmp_path / "set"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("macfsi: regress: cases ['nope'] are not in the set") and err.endswith("valid: a")


# ---------------------------------------------------------------------- proofs
@pytest.fixture(scope="module")
def slice_set(tmp_path_factory):
    """A one-case slice set and its baseline, written by ``macfsi regress --update``."""
    tmp = tmp_path_factory.mktemp("slice-set")
    rset = write_set(tmp, {"slice_small": (SLICE_CASE, 'description = "slice model, draft, 12 steps"')})
    out = tmp / "update"
    assert main(["regress", "--suite", str(rset.path), "--update", "--out", str(out), "--quiet"]) == 0
    return rset


def test_an_unchanged_rerun_passes_and_writes_its_reports(slice_set, tmp_path, capsys):
    out = tmp_path / "check"
    assert main(["regress", "--suite", str(slice_set.path), "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "no regression" in printed and "| slice_small | slice model, draft, 12 steps |" in printed
    suite = ET.parse(out / REPORT_XML).getroot()
    assert suite.get("failures") == "0" and int(suite.get("tests")) > 20
    report = (out / REPORT_MD).read_text()
    assert "| slice_small | efficiency |" in report
    assert "| slice_small | slice model, draft, 12 steps |" in report  # the case table says what it is


def test_a_baseline_written_with_one_thread_passes_with_two(slice_set, tmp_path, monkeypatch):
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        monkeypatch.setenv(var, "2")
    result = regress(slice_set, tmp_path, progress=False)
    assert result.checks and not result.failed


def test_a_residual_figure_is_held_to_the_tolerance_of_what_it_balances(slice_set, tmp_path):
    """The energy balance error is a fraction of the input energy, round-off near zero: a
    baseline moved by 0.5 x the tolerance (1e-6 here) still passes although that is a large
    part of the figure itself; moved by 2 x the tolerance, it is a regression."""
    for shift, passes in ((0.5e-6, True), (2e-6, False)):
        base = tmp_path / f"baselines-{shift:g}"
        shutil.copytree(slice_set.baselines, base)
        stored = json.loads((base / "slice_small" / BASELINE_FILE).read_text())
        value = stored["summary"]["energy_balance_error"]
        assert abs(shift) > 1e3 * 1e-6 * abs(value)  # 1e-6 of the figure itself: far outside
        stored["summary"]["energy_balance_error"] = value + shift
        (base / "slice_small" / BASELINE_FILE).write_text(json.dumps(stored))
        moved = dataclasses.replace(slice_set, baselines=base)
        result = regress(moved, tmp_path / f"run-{shift:g}", progress=False)
        assert {c.quantity for c in result.failed} == (set() if passes else {"energy_balance_error"})


def test_a_half_percent_stiffer_matrix_is_a_regression_naming_what_moved(slice_set, tmp_path, capsys):
    runner = Perturbed(CaseRunner({"slice_small": "run"}), "material")
    result = regress(slice_set, tmp_path, runner=runner, progress=False)
    moved = {c.quantity for c in result.failed}
    assert {"efficiency", "energy_input", "history stress_avg", "history p_center"} <= moved
    assert {"status", "steps", "history t", "history strain"}.isdisjoint(moved)  # the load is the same
    assert "REGRESSION" in (tmp_path / REPORT_MD).read_text()
    assert ET.parse(tmp_path / REPORT_XML).getroot().get("failures") == str(len(result.failed))


@pytest.mark.openfoam
def test_a_half_percent_larger_fluid_traction_is_a_regression_in_the_3d_run(tmp_path, monkeypatch):
    """The 3D baseline is written with one thread per run; the same code with two passes
    (measured: 4.5e-7 of the peak in the fluid's p, trilinear solid; tolerance here 1e-6);
    scaled tractions fail."""
    rset = write_set(tmp_path, {"fsi_small": (FSI_CASE, "fields = [3]")})
    regress(rset, tmp_path / "update", update=True, progress=False)
    with monkeypatch.context() as env:
        for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
            env.setenv(var, "2")
        same = regress(rset, tmp_path / "same", progress=False)
    assert same.checks and not same.failed
    runner = Perturbed(CaseRunner({"fsi_small": "run"}), "traction")
    result = regress(rset, tmp_path / "perturbed", runner=runner, progress=False)
    moved = {c.quantity for c in result.failed}
    assert {"history stress_avg", "history cavity_volume", "step 00003 solid displacement"} <= moved
    assert "history top_displacement" not in moved
