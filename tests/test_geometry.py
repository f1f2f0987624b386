"""Cross-section solver: shapes solved from the volume fractions, D_h, infeasible inputs."""

import math

import numpy as np
import pytest

from orchestrator.problem.geometry import CAVITY_SHAPES, GeometryConfig, cross_section
from orchestrator.problem.scene import SceneError, scene_from_dict

#: A feasible gap for every shape (the 0.1 mm default is too narrow for ellipse and hourglass).
GAPS = {"slot": 0.1e-3, "rounded_slot": 0.1e-3, "ellipse": 0.2e-3, "hourglass": 0.15e-3}


def config(shape: str, **kw) -> GeometryConfig:
    return GeometryConfig(cavity_shape=shape, cavity_gap=kw.pop("cavity_gap", GAPS[shape]), **kw)


def test_default_slot_closed_form():
    """Default slot: height A/g = 1.5 mm, wall t from (g + 2t)(2h + 2t) - 2gh = 0.243 H W,
    outer 0.3611 x 1.7611 mm, D_h = 4A/P = 4 (0.15 mm^2) / 3.2 mm = 0.1875 mm (rel. 1e-12).
    The quoted t and outer sizes have 4 digits: each must round to them (half a unit of the
    last digit, e.g. 0.00005 / 0.1306; measured 2.6e-4, 8.7e-5, 1.8e-5 relative)."""
    s = cross_section(GeometryConfig())
    H, W, g = 2e-3, 1e-3, 0.1e-3
    h, t = s.cavity_half_height, s.wall_thickness
    assert 2 * h == pytest.approx(0.075 * H * W / g, rel=1e-12)
    assert (g + 2 * t) * (2 * h + 2 * t) - 2 * g * h == pytest.approx(0.243 * H * W, rel=1e-12)
    assert t == pytest.approx(0.1306e-3, rel=0.00005 / 0.1306)
    assert 2 * s.tube_outer_half_width == pytest.approx(0.3611e-3, rel=0.00005 / 0.3611)
    assert 2 * s.tube_outer_half_height == pytest.approx(1.7611e-3, rel=0.00005 / 1.7611)
    assert s.cavity_perimeter == pytest.approx(2 * g + 4 * h, rel=1e-12)
    assert s.hydraulic_diameter == pytest.approx(4 * (2 * g * h) / (2 * g + 4 * h), rel=1e-12)
    assert s.hydraulic_diameter == pytest.approx(0.1875e-3, rel=1e-12)
    assert "D_h = 0.1875 mm" in s.describe()


@pytest.mark.parametrize("shape", CAVITY_SHAPES)
def test_fractions_and_curves(shape):
    """Every shape reproduces both volume fractions (rel. 1e-9) and its boundary polylines run
    from y = 0 to x = 0 with the tube surface outside the cavity wall."""
    cfg = config(shape)
    s = cross_section(cfg)
    assert s.fluid_volume_fraction == pytest.approx(cfg.fluid_volume_fraction, rel=1e-9)
    assert s.tube_volume_fraction == pytest.approx(cfg.tube_volume_fraction, rel=1e-9)
    assert s.hydraulic_diameter == pytest.approx(4 * s.cavity_area / s.cavity_perimeter, rel=1e-12)
    for curve, top in ((s.cavity_curve, s.cavity_half_height), (s.outer_curve, s.tube_outer_half_height)):
        assert curve[0, 1] == 0.0 and abs(curve[-1, 0]) < 1e-15
        assert curve[-1, 1] == pytest.approx(top, rel=1e-12)
    assert s.outer_curve[:, 0].max() == pytest.approx(s.tube_outer_half_width, rel=1e-9)
    assert s.tube_outer_half_width < 0.5 * cfg.cell_width
    assert s.tube_outer_half_height < 0.5 * cfg.cell_height
    # the polylines are polygons of the true curves (65 points per piece): their areas agree
    # to 3e-3 (measured at most 7.2e-4, rounded slot's outer curve; a straight slot: 2e-15)
    for curve, area in ((s.cavity_curve, s.cavity_area), (s.outer_curve, s.cavity_area + s.tube_area)):
        x, y = np.r_[0.0, curve[:, 0]], np.r_[0.0, curve[:, 1]]
        assert 4 * 0.5 * (x @ np.roll(y, -1) - y @ np.roll(x, -1)) == pytest.approx(area, rel=3e-3)


def test_shape_formulas():
    """Rounded slot: A = g (2h - g) + pi g^2 / 4, P = 2 (2h - g) + pi g; ellipse: A = pi a h,
    P vs a 20001-point polygon (rel. 1e-6); hourglass waist = waist_ratio * gap and an
    hourglass with waist_ratio 1 is the slot (rel. 1e-9)."""
    g = 0.1e-3
    r = cross_section(config("rounded_slot"))
    h = r.cavity_half_height
    assert r.cavity_area == pytest.approx(g * (2 * h - g) + math.pi * g * g / 4, rel=1e-12)
    assert r.cavity_perimeter == pytest.approx(2 * (2 * h - g) + math.pi * g, rel=1e-12)

    e = cross_section(config("ellipse"))
    a, b = e.half_gap, e.cavity_half_height
    assert e.cavity_area == pytest.approx(math.pi * a * b, rel=1e-12)
    th = np.linspace(0, 2 * math.pi, 20001)
    assert e.cavity_perimeter == pytest.approx(
        np.hypot(np.diff(a * np.cos(th)), np.diff(b * np.sin(th))).sum(), rel=1e-6
    )

    hg = cross_section(config("hourglass", waist_ratio=0.4))
    assert hg.cavity_curve[0, 0] == pytest.approx(0.4 * hg.half_gap, rel=1e-12)
    flat = cross_section(config("hourglass", cavity_gap=g, waist_ratio=1.0))
    slot = cross_section(config("slot"))
    assert flat.cavity_half_height == pytest.approx(slot.cavity_half_height, rel=1e-9)
    assert flat.wall_thickness == pytest.approx(slot.wall_thickness, rel=1e-9)


@pytest.mark.parametrize(
    "kw, keys",
    [
        # cavity taller than the cell: 0.3 * 2 mm^2 / 0.1 mm = 6 mm > 2 mm
        (
            dict(shape="slot", fluid_volume_fraction=0.3, tube_volume_fraction=0.6),
            [
                "geometry.fluid_volume_fraction = 0.3",
                "geometry.cavity_gap",
                "geometry.cell_height",
                "fluid_volume_fraction < 0.1 ",
            ],
        ),
        # the tube wall does not fit around the default cavity
        (
            dict(shape="slot", tube_volume_fraction=0.6),
            [
                "geometry.tube_volume_fraction = 0.6",
                "geometry.fluid_volume_fraction",
                "tube_volume_fraction <",
            ],
        ),
        # the default gap is too narrow for an ellipse of this area plus its wall
        (dict(shape="ellipse", cavity_gap=0.1e-3), ["geometry.tube_volume_fraction", "'ellipse'"]),
        # the two semicircles of a wide rounded slot exceed the cavity area
        (dict(shape="rounded_slot", cavity_gap=0.5e-3), ["geometry.fluid_volume_fraction", "cavity_gap"]),
        (dict(shape="hourglass", cavity_gap=0.1e-3), ["geometry.fluid_volume_fraction", "'hourglass'"]),
    ],
)
def test_infeasible_raises_scene_error(kw, keys):
    """Infeasible sections raise SceneError naming the keys, values and a range that fits."""
    shape = kw.pop("shape")
    with pytest.raises(SceneError) as err:
        cross_section(config(shape, **kw))
    for key in keys:
        assert key in str(err.value)


def test_scene_validation_uses_cross_section():
    """Scene loading rejects an infeasible section (SceneError) and accepts the default."""
    scene_from_dict({})
    with pytest.raises(SceneError, match="tube_volume_fraction"):
        scene_from_dict({"geometry": {"tube_volume_fraction": 0.6}})
