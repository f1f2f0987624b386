"""The command line: case directories, Pi groups, errors before work."""

import json
import os

import pytest

from orchestrator.workflows.cli import main


def test_case_writes_a_runnable_directory(tmp_path, capsys):
    """macfsi case: resolved scene, OpenFOAM case, meshes as VTU and an executable run.sh."""
    out = tmp_path / "case"
    assert (
        main(
            [
                "case",
                "cases/default.toml",
                "--out",
                str(out),
                "--set",
                "numerics.mesh=draft",
                "--set",
                "fluid.mu=2.0",
            ]
        )
        == 0
    )
    for rel in (
        "scene.toml",
        "fluid/system/controlDict",
        "fluid/constant/polyMesh/boundary",
        "fluid/case.foam",
        "solid_mesh.vtu",
        "fluid_mesh.vtu",
    ):
        assert (out / rel).exists(), rel
    assert os.access(out / "run.sh", os.X_OK)
    assert "mu = 2.0" in (out / "scene.toml").read_text()
    assert "macfsi run" in capsys.readouterr().out


def test_pi_prints_the_groups_as_json(capsys):
    assert main(["pi", "cases/default.toml", "--json"]) == 0
    groups = json.loads(capsys.readouterr().out)
    assert {"reynolds", "inertia_tube", "inertia_matrix", "stiffness_tube", "regime"} <= set(groups)


def test_run_needs_out_for_a_scene_file_and_names_bad_keys(capsys):
    assert main(["run", "cases/default.toml"]) == 2
    assert "--out DIR is required" in capsys.readouterr().err
    assert main(["run", "cases/default.toml", "--out", "x", "--set", "coupling.method=newton"]) == 2
    assert "coupling.method = 'newton' is not one of constant, aitken, iqn-ils" in capsys.readouterr().err


# ------------------------------------------------------------------ one-line errors, exit 2
def one_line_error(capsys) -> str:
    """stderr of a command that failed on bad input: one line (no traceback)."""
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("macfsi: "), captured.err
    return lines[0]


def out_commands(out):
    return {
        "mesh": ["mesh", "cases/default.toml", "--out", out],
        "case": ["case", "cases/default.toml", "--out", out],
        "solid": ["solid", "cases/default.toml", "--out", out],
        "run": ["run", "cases/default.toml", "--out", out],
        "sweep": ["sweep", "cases/sweep_example.toml", "--out", out],
    }


@pytest.mark.parametrize("command", ["mesh", "case", "solid", "run", "sweep"])
@pytest.mark.parametrize("kind", ["proc", "file", "under_file"])
def test_unwritable_out_is_one_line_naming_the_path(tmp_path, capsys, command, kind):
    """--out in /proc (no directory can be made there), an existing file, or a path under
    one: exit 2 and one line naming the path, before any work; nothing is created."""
    afile = tmp_path / "afile"
    afile.write_text("")
    out = {"proc": "/proc/macfsi-out", "file": str(afile), "under_file": str(afile / "out")}[kind]
    assert main(out_commands(out)[command]) == 2
    line = one_line_error(capsys)
    assert f"--out {out}" in line
    assert {
        "proc": "cannot write in /proc",
        "file": "is an existing file",
        "under_file": f"is under {afile}, which is an existing file",
    }[kind] in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only directories")
def test_out_under_a_read_only_directory_is_one_line(tmp_path, capsys):
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o555)
    assert main(["mesh", "cases/default.toml", "--out", str(locked / "out")]) == 2
    assert f"--out {locked / 'out'}: cannot write in {locked}" in one_line_error(capsys)


def test_resume_of_a_missing_directory_says_so(tmp_path, capsys):
    """run DIR --resume and run SCENE --out DIR --resume with no DIR: exit 2, one line."""
    missing = tmp_path / "gone"
    assert main(["run", str(missing), "--resume"]) == 2
    assert f"run {missing} --resume: {missing} does not exist" in one_line_error(capsys)
    assert main(["run", "cases/default.toml", "--out", str(missing), "--resume"]) == 2
    assert f"{missing} does not exist, so there is no run to resume" in one_line_error(capsys)
    assert not missing.exists()


def test_run_of_a_directory_without_scene_toml_says_so(tmp_path, capsys):
    assert main(["run", str(tmp_path)]) == 2
    assert f"run {tmp_path}: the directory has no scene.toml" in one_line_error(capsys)


def test_run_of_an_infeasible_amplitude_is_refused_naming_it(tmp_path, capsys):
    """A/H = -0.4 is inside the key's range but past where the dry section closes
    (draft: A/H = -0.0253): an invalid scene naming both, and no run directory."""
    out = tmp_path / "run"
    assert (
        main(
            [
                "run",
                "cases/default.toml",
                "--out",
                str(out),
                "--set",
                "numerics.mesh=draft",
                "--set",
                "loading.amplitude_ratio=-0.4",
                "--quiet",
            ]
        )
        == 2
    )
    line = one_line_error(capsys)
    assert line.startswith(
        "macfsi: invalid scene: loading.amplitude_ratio = -0.4: the dry "
        "cross-section (draft mesh) closes its cavity side walls to 95 % at "
        "A/H = -0.0253"
    )
    assert not out.exists()


def test_a_participant_failure_is_a_run_failure_with_exit_1(tmp_path, capsys, monkeypatch):
    """A SolidFailed escaping the model: 'run failed', exit 1, the solver's message."""
    from orchestrator.coupling.participants import SolidFailed

    def broken(*args, **kwargs):
        raise SolidFailed("section solve at v = -0.0008 m: no convergence after 4 cuts")

    monkeypatch.setattr("orchestrator.models.slice.run_slice", broken)
    assert (
        main(
            [
                "run",
                "cases/default.toml",
                "--out",
                str(tmp_path / "run"),
                "--quiet",
                "--set",
                "numerics.mesh=draft",
                "--set",
                "numerics.fidelity=slice",
            ]
        )
        == 1
    )
    assert "macfsi: run failed: SolidFailed: section solve at v = -0.0008 m" in capsys.readouterr().err
