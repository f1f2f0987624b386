"""The command line: case directories, Pi groups, errors before work."""

import json
import os

from orchestrator.workflows.cli import main


def test_case_writes_a_runnable_directory(tmp_path, capsys):
    """macfsi case: resolved scene, OpenFOAM case, meshes as VTU and an executable run.sh."""
    out = tmp_path / "case"
    assert main(["case", "cases/default.toml", "--out", str(out), "--set", "numerics.mesh=draft",
                 "--set", "fluid.mu=2.0"]) == 0
    for rel in ("scene.toml", "fluid/system/controlDict", "fluid/constant/polyMesh/boundary",
                "fluid/case.foam", "solid_mesh.vtu", "fluid_mesh.vtu"):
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
