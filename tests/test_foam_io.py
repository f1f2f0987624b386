"""OpenFOAM file I/O: our writer and reader agree, and we read what OpenFOAM writes."""

from __future__ import annotations

import os
import subprocess

import numpy as np
import pytest

from foam_case import MissingOutputError, layout
from foam_case.foamfile import (
    Dimensions,
    FaceList,
    FoamHeader,
    FoamParseError,
    Uniform,
    parse_foam,
    read_foam,
    render_foam,
    write_foam,
)
from foam_case.mesh import PolyMesh, box_mesh, patch_point_order, read_polymesh, write_polymesh

FORMATS = ["ascii", "binary"]


def _roundtrip(body, fmt="ascii", cls="dictionary"):
    return parse_foam(render_foam(FoamHeader(cls, "x", "0", fmt), body)).body


@pytest.mark.parametrize("fmt", FORMATS)
def test_dictionary_round_trip_keeps_every_value_type(fmt):
    rng = np.random.default_rng(0)
    body = {
        "dimensions": Dimensions((0, 2, -2, 0, 0, 0, 0)),
        "internalField": Uniform((0.0, 1.5, -2.25e-7)),
        "scalars": rng.normal(size=7),
        "vectors": rng.normal(size=(5, 3)),
        "boundaryField": {
            "wall": {"type": "fixedValue", "value": rng.normal(size=(4, 3))},
            '"(sym.*)"': {"type": "symmetryPlane"},
            "exit": {"type": "fixedValue", "value": Uniform(0.0)},
        },
        "scheme": ("Gauss", "linear"),
        "div(phi,U)": ("Gauss", "linearUpwind", "grad(U)"),
        "names": ["wall", "exit"],
        "flag": True,
        "count": 3,
        "empty": np.zeros((0, 3)),
    }
    back = _roundtrip(body, fmt)
    assert back["dimensions"] == body["dimensions"]
    assert back["internalField"] == body["internalField"]
    np.testing.assert_array_equal(back["scalars"], body["scalars"])  # exact: repr / raw bytes
    np.testing.assert_array_equal(back["vectors"], body["vectors"])
    np.testing.assert_array_equal(
        back["boundaryField"]["wall"]["value"], body["boundaryField"]["wall"]["value"]
    )
    assert back["boundaryField"]['"(sym.*)"'] == {"type": "symmetryPlane"}
    assert back["boundaryField"]["exit"]["value"] == Uniform(0.0)
    assert back["scheme"] == ("Gauss", "linear")
    assert back["div(phi,U)"] == ("Gauss", "linearUpwind", "grad(U)")
    assert back["names"] == ["wall", "exit"] and back["flag"] is True and back["count"] == 3
    assert back["empty"].shape == (0, 3)


def test_binary_lists_are_raw_little_endian_doubles():
    data = render_foam(FoamHeader("volScalarField", "p", "0", "binary"), {"value": np.array([1.0, 2.0])})
    assert b"nonuniform List<scalar> 2\n(" + np.array([1.0, 2.0], "<f8").tobytes() + b")" in data


def test_parser_handles_comments_directives_and_counted_lists():
    text = b"""
    FoamFile { version 2.0; format ascii; class dictionary; object d; }
    // line comment
    /* block
       comment */
    #include "other"
    a 1e-05;   b -3;  c 2(x y);  d 3{0.5};
    sub { inGroups 1(wall); e (1 2 3); }
    """
    d = parse_foam(text).body
    assert d["#include"] == '"other"'
    assert d["a"] == 1e-05 and d["b"] == -3 and d["c"] == ["x", "y"] and d["d"] == [0.5] * 3
    assert d["sub"] == {"inGroups": ["wall"], "e": [1, 2, 3]}


@pytest.mark.parametrize(
    "text, message",
    [
        (b"a 1", "not terminated"),
        (b"a { b 1;", "end of file"),
        (b"a nonuniform List<foo> 0();", "unsupported"),
    ],
)
def test_parse_errors_name_the_file_and_line(text, message):
    with pytest.raises(FoamParseError, match=rf"myfile: line \d+: .*{message}"):
        parse_foam(text, "myfile")


def test_patch_point_order_is_first_appearance_walking_the_faces():
    quads = np.array([[5, 2, 7, 1], [7, 2, 9, 3]])
    np.testing.assert_array_equal(patch_point_order(quads), [5, 2, 7, 1, 9, 3])


@pytest.mark.parametrize("fmt", FORMATS)
def test_polymesh_round_trip(tmp_path, fmt):
    mesh = PolyMesh.from_hex(
        box_mesh(1.0, 2.0, 3.0, 2, 3, 4), {n: "patch" for n in box_mesh(1, 2, 3, 1, 1, 1).patches}
    )
    write_polymesh(tmp_path, mesh, fmt)
    back = read_polymesh(tmp_path / layout.POLYMESH_DIR)
    np.testing.assert_array_equal(back.points, mesh.points)
    np.testing.assert_array_equal(back.faces.as_quads(), mesh.faces.as_quads())
    np.testing.assert_array_equal(back.owner, mesh.owner)
    np.testing.assert_array_equal(back.neighbour, mesh.neighbour)
    assert back.patches == mesh.patches


def test_write_foam_is_atomic_and_creates_folders(tmp_path):
    path = write_foam(tmp_path / "a" / "b", FoamHeader("dictionary", "b"), {"x": 1})
    assert read_foam(path).body == {"x": 1}
    assert not list(tmp_path.glob("a/*.tmp"))


# ----------------------------------------------------------------- files OpenFOAM wrote


def _block_mesh(case, fmt):
    """A 2x3x4 box meshed by OpenFOAM's blockMesh, written in ``fmt``."""
    control = {
        "application": "blockMesh",
        "startFrom": "startTime",
        "startTime": 0,
        "stopAt": "endTime",
        "endTime": 1,
        "deltaT": 1,
        "writeControl": "timeStep",
        "writeInterval": 1,
        "writeFormat": fmt,
    }
    write_foam(case / "system/controlDict", FoamHeader("dictionary", "controlDict", "system"), control)
    corners = [[0, 0, 0], [1, 0, 0], [1, 2, 0], [0, 2, 0], [0, 0, 3], [1, 0, 3], [1, 2, 3], [0, 2, 3]]
    bmd = {
        "convertToMeters": 1,
        "vertices": [tuple(float(c) for c in v) for v in corners],
        "blocks": [("hex", list(range(8)), (2, 3, 4), "simpleGrading", (1, 1, 1))],
        "boundary": [
            "wall",
            {"type": "wall", "faces": [[1, 2, 6, 5], [3, 7, 6, 2]]},
            "sym",
            {"type": "symmetry", "faces": [[0, 4, 7, 3], [0, 1, 5, 4], [0, 3, 2, 1]]},
            "exit",
            {"type": "patch", "faces": [[4, 5, 6, 7]]},
        ],
    }
    write_foam(case / "system/blockMeshDict", FoamHeader("dictionary", "blockMeshDict", "system"), bmd)
    env = {**os.environ, **layout.FOAM_ENV}
    subprocess.run(["blockMesh", "-case", str(case)], check=True, capture_output=True, env=env)
    return read_polymesh(case / layout.POLYMESH_DIR)


@pytest.mark.openfoam
@pytest.mark.parametrize("fmt", FORMATS)
def test_reads_polymesh_written_by_blockmesh(tmp_path, fmt):
    mesh = _block_mesh(tmp_path, fmt)
    assert len(mesh.points) == 3 * 4 * 5 and mesh.n_cells == 24
    assert [(p.name, p.type, p.size) for p in mesh.patches] == [
        ("wall", "wall", 20),
        ("sym", "symmetry", 26),
        ("exit", "patch", 6),
    ]
    quads = mesh.faces.as_quads()
    assert len(quads) == mesh.patches[-1].start + mesh.patches[-1].size
    # every face points out of its owner: the divergence theorem gives the box volume
    from foam_case.mesh import face_geometry

    centres, areas = face_geometry(mesh.points, quads)
    bnd = slice(mesh.n_internal_faces, None)
    assert np.einsum("ij,ij->", centres[bnd], areas[bnd]) / 3 == pytest.approx(6.0)
    # and it is the same mesh as our conversion of the same box (up to numbering)
    ours = PolyMesh.from_hex(
        box_mesh(1.0, 2.0, 3.0, 2, 3, 4), {n: "patch" for n in box_mesh(1, 2, 3, 1, 1, 1).patches}
    )
    assert ours.n_internal_faces == mesh.n_internal_faces
    # to blockMesh's written digits: measured 2.5e-10 (ascii), 2e-16 (binary)
    np.testing.assert_allclose(np.sort(mesh.points, axis=0), np.sort(ours.points, axis=0), rtol=1e-9)


@pytest.mark.openfoam
@pytest.mark.parametrize("fmt", FORMATS)
def test_reads_fields_written_by_pimplefoam(tmp_path, fmt):
    from foam_case.case import CaseConfig, write_case
    from foam_case.runner import FoamRunner
    from foam_case.units import FluidProperties

    mesh = box_mesh(5e-5, 7.5e-4, 1e-2, 2, 3, 4)
    case = write_case(
        tmp_path / "c", mesh, CaseConfig(FluidProperties(970.0, 1.0), write_format=fmt, n_outer_correctors=2)
    )
    runner = FoamRunner(case)
    d = np.zeros((len(runner.wall_point_ids), 3))
    d[:, 0] = -1e-7 * mesh.points[runner.wall_point_ids, 0] / 5e-5
    runner.step(0.0, 1e-4, d)
    t = case.case_dir / "0.0001"
    u = read_foam(t / "U")
    assert u.header.format == fmt and u.header.cls == "volVectorField"
    assert u.body["internalField"].shape == (mesh.n_cells, 3)
    assert u.body["dimensions"] == Dimensions((0, 1, -1, 0, 0, 0, 0))
    pd = read_foam(t / "pointDisplacement").body
    np.testing.assert_allclose(pd["boundaryField"]["wall"]["value"], d[case.wall_to_foam], atol=1e-20)
    phi = read_foam(t / "phi").body["boundaryField"]["exit"]["value"]
    assert phi.shape == (6,) and np.all(phi > 0)  # fluid squeezed out through the exit
    points = read_foam(t / "polyMesh" / "points").body
    np.testing.assert_allclose(
        points[runner.wall_point_ids], mesh.points[runner.wall_point_ids] + d, atol=1e-15
    )
    # and our writer reproduces OpenFOAM's file exactly enough to be read back identically
    again = parse_foam(render_foam(u.header, u.body)).body
    np.testing.assert_array_equal(again["internalField"], u.body["internalField"])


def test_facelist_rejects_non_quads():
    faces = FaceList(np.array([0, 3, 7]), np.arange(7))
    with pytest.raises(ValueError, match="not every face"):
        faces.as_quads()


@pytest.mark.parametrize("fmt", ["ascii", "binary"])
def test_cell_fields_are_read_back_from_a_time_directory(tmp_path, fmt):
    """read_cell_field: a non-uniform scalar and vector field exactly, a uniform one
    expanded to every cell; time_directories: the numeric directories and their times."""
    from foam_case import read_cell_field, time_directories

    p, u = np.linspace(-1.5, 2.5, 4), np.arange(12.0).reshape(4, 3) / 7
    for name, cls, values in (("p", "volScalarField", p), ("U", "volVectorField", u)):
        body = {
            "dimensions": Dimensions((0, 2, -2, 0, 0, 0, 0)),
            "internalField": values,
            "boundaryField": {},
        }
        write_foam(tmp_path / "0.0125" / name, FoamHeader(cls, name, "0.0125", fmt), body)
    body = {
        "dimensions": Dimensions((0, 2, -2, 0, 0, 0, 0)),
        "internalField": Uniform(3.0),
        "boundaryField": {},
    }
    write_foam(tmp_path / "0" / "p", FoamHeader("volScalarField", "p", "0", fmt), body)
    (tmp_path / "constant").mkdir()
    assert time_directories(tmp_path) == {"0.0125": 0.0125, "0": 0.0}
    np.testing.assert_array_equal(read_cell_field(tmp_path, "0.0125", "p", 4), p)
    np.testing.assert_array_equal(read_cell_field(tmp_path, "0.0125", "U", 4), u)
    np.testing.assert_array_equal(read_cell_field(tmp_path, "0", "p", 4), np.full(4, 3.0))
    with pytest.raises(MissingOutputError, match="0.0125/T does not exist"):
        read_cell_field(tmp_path, "0.0125", "T", 4)
