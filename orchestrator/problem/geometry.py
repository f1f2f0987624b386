"""Cross-section of one tube/matrix cell: the cavity and tube wall solved from the volume fractions.

The modelled quarter cross-section is ``0 <= x <= W/2, 0 <= y <= H/2`` (loading along y).
The cavity is centred at the origin, its side walls near ``x = +-g/2`` (g = cavity gap) and
its long side along y. The tube wall is a uniform offset of the cavity boundary by the wall
thickness t. Two facts fix the section:

* cavity area (full section) ``A = fluid_volume_fraction * H * W`` fixes the cavity height,
* tube wall area ``fraction_tube * H * W`` fixes t.

Shapes (a = g/2 is the half gap):

``slot``
    rectangle ``|x| <= a, |y| <= h``; the offset keeps square corners (mitred).
``rounded_slot``
    straight side walls ``x = +-a`` ending in semicircles of radius a; round offset.
``ellipse``
    semi-axes a (x) and h (y); the offset is the exact parallel curve.
``hourglass``
    side walls ``x = +-a (w + (1 - w) (y/h)^2)`` with w = waist_ratio (a waist of w*g at
    y = 0) and flat square ends; the side walls are offset along their normals, the corners
    are mitred (the slot is the case w = 1).

All lengths are metres. Everything here is cheap (a few ms): :func:`cross_section` runs
during scene validation and raises :class:`~orchestrator.problem.fields.SceneError` for a section
that does not fit.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import brentq
from scipy.special import ellipe

from .fields import SceneError, choice, quantity

CAVITY_SHAPES = ("slot", "rounded_slot", "ellipse", "hourglass")


@dataclass(frozen=True)
class GeometryConfig:
    """Quarter cross-section x half length of one tube/matrix cell (SI)."""

    cell_height: float = quantity(2.0e-3, "m", 0.0, doc="H, cell height along y (loading direction)")
    cell_width: float = quantity(1.0e-3, "m", 0.0, doc="W, cell width along x")
    tube_half_length: float = quantity(10.0e-3, "m", 0.0, doc="L_T, tube half-length along z")
    cavity_shape: str = choice("slot", CAVITY_SHAPES, doc="cavity cross-section shape")
    cavity_gap: float = quantity(0.1e-3, "m", 0.0, doc="cavity width along x (distance between side walls)")
    tube_volume_fraction: float = quantity(0.243, "1", 0.0, 1.0, doc="tube wall material / cell")
    fluid_volume_fraction: float = quantity(0.075, "1", 0.0, 1.0, doc="cavity / cell")
    waist_ratio: float = quantity(
        0.5, "1", 0.0, 1.0, hi_open=False, doc="hourglass: gap at y=0 / gap at the ends"
    )


#: Where a smooth cavity wall is split into its side and end pieces (the mesh joins its side
#: and end blocks there): the point whose outward normal makes this angle with the x axis.
SPLIT_ANGLE = math.pi / 4
#: Square corners: the through-the-wall mesh lines fan out over this many wall thicknesses.
CORNER_FAN = 1.5

_N_PLOT = 65  # points per boundary piece in the plotting polylines
_N_AREA = 1025  # samples for the numerically integrated (hourglass) offset area
_GAUSS = np.polynomial.legendre.leggauss(16)  # side-wall arc length quadrature

Piece = Callable[[NDArray[np.float64]], tuple[NDArray[np.float64], NDArray[np.float64]]]


@dataclass(frozen=True, eq=False)
class CrossSection:
    """The cell cross-section solved from a :class:`GeometryConfig` (SI units, metres).

    Areas, perimeter and hydraulic diameter are of the whole cross-section (four quarters);
    extents are half-extents (quarter section).

    Attributes
    ----------
    shape : str
        Cavity shape (one of ``CAVITY_SHAPES``).
    cell_height, cell_width : float
        H and W of the cell (m).
    half_gap : float
        a = g/2, half the distance between the cavity side walls at the ends (m).
    waist_ratio : float
        Hourglass waist gap / end gap (1 for the other shapes).
    cavity_half_height : float
        h, the cavity extends over ``|y| <= h`` (m).
    wall_thickness : float
        t, the uniform offset from the cavity boundary to the tube surface (m).
    cavity_area, cavity_perimeter : float
        A (m^2) and wetted perimeter P (m) of the cavity.
    hydraulic_diameter : float
        D_h = 4 A / P (m).
    tube_area : float
        Area of tube wall material (m^2).
    tube_outer_half_width, tube_outer_half_height : float
        Largest x and y of the tube surface (m).
    cavity_curve, outer_curve : ndarray, shape (K, 2)
        Quarter polylines (x, y) of the cavity wall and of the tube surface, from y = 0 to
        x = 0 (for plotting; the mesh uses :meth:`side` and :meth:`end`).
    """

    shape: str
    cell_height: float
    cell_width: float
    half_gap: float
    waist_ratio: float
    cavity_half_height: float
    wall_thickness: float
    cavity_area: float
    cavity_perimeter: float
    hydraulic_diameter: float
    tube_area: float
    tube_outer_half_width: float
    tube_outer_half_height: float
    cavity_curve: NDArray[np.float64] = field(repr=False)
    outer_curve: NDArray[np.float64] = field(repr=False)

    @property
    def fluid_volume_fraction(self) -> float:
        """Cavity area / cell area."""
        return self.cavity_area / (self.cell_height * self.cell_width)

    @property
    def tube_volume_fraction(self) -> float:
        """Tube wall area / cell area."""
        return self.tube_area / (self.cell_height * self.cell_width)

    def side(self, sigma: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Side piece of the quarter boundary, from y = 0 (sigma = 0) to the split point (1).

        Returns the cavity-wall points and the matching tube-surface points, each (n, 2) m;
        a cavity point and its tube point are joined by a through-the-wall line.
        """
        return _pieces(self)[0](np.asarray(sigma, dtype=float))

    def end(self, sigma: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """End piece of the quarter boundary, from the split point (sigma = 0) to x = 0 (1)."""
        return _pieces(self)[1](np.asarray(sigma, dtype=float))

    def describe(self) -> str:
        """A few lines for logs and reports (mm)."""
        mm = 1e3
        return "\n".join(
            [
                f"cavity {self.shape}: {2 * self.half_gap * mm:.4g} mm gap"
                + (
                    f" (waist {2 * self.half_gap * self.waist_ratio * mm:.4g} mm)"
                    if self.shape == "hourglass"
                    else ""
                )
                + f" x {2 * self.cavity_half_height * mm:.4g} mm tall, "
                f"area {self.cavity_area * mm**2:.4g} mm^2, "
                f"perimeter {self.cavity_perimeter * mm:.4g} mm, "
                f"D_h = {self.hydraulic_diameter * mm:.4g} mm",
                f"tube wall {self.wall_thickness * mm:.4g} mm thick, outer "
                f"{2 * self.tube_outer_half_width * mm:.4g} x "
                f"{2 * self.tube_outer_half_height * mm:.4g} mm",
                f"cell {self.cell_width * mm:.4g} x {self.cell_height * mm:.4g} mm: fluid fraction "
                f"{self.fluid_volume_fraction:.4g}, tube fraction {self.tube_volume_fraction:.4g}",
            ]
        )


# --------------------------------------------------------------------------- shapes
# Each shape is described in the quarter section by small closed-form pieces: the cavity
# half-height for a quarter area, the quarter perimeter, the quarter wall area and outer
# extents for a thickness t, and the boundary pieces used by the mesh.


@dataclass(frozen=True)
class _Shape:
    name: str
    a: float  # half gap (m)
    w: float  # waist ratio (square-ended shapes), 1 otherwise

    # -- cavity ------------------------------------------------------------------
    def area(self, h: float) -> float:
        """Quarter cavity area for half-height h."""
        a = self.a
        if self.name == "ellipse":
            return math.pi * a * h / 4.0
        if self.name == "rounded_slot":
            return a * (h - a) + math.pi * a * a / 4.0
        return a * h * (self.w + (1.0 - self.w) / 3.0)

    def half_height(self, area_q: float) -> float:
        """Inverse of :meth:`area` (all shapes are linear in h)."""
        h0 = self.a if self.name == "rounded_slot" else 0.0  # smallest possible h
        slope = self.area(h0 + 1.0) - self.area(h0)
        return h0 + (area_q - self.area(h0)) / slope

    def perimeter(self, h: float) -> float:
        """Quarter cavity perimeter."""
        a = self.a
        if self.name == "ellipse":
            big, small = max(a, h), min(a, h)
            return big * float(ellipe(1.0 - (small / big) ** 2))
        if self.name == "rounded_slot":
            return (h - a) + math.pi * a / 2.0
        # side-wall arc length by Gauss-Legendre (exact for the slot), plus the flat end
        xg, wg = _GAUSS
        y = 0.5 * h * (xg + 1.0)
        return float(0.5 * h * wg @ np.sqrt(1.0 + _dx(self, h, y) ** 2)) + a

    # -- tube wall -----------------------------------------------------------------
    def wall_area(self, h: float, t: float) -> float:
        """Quarter tube-wall area for thickness t."""
        if self.name == "hourglass":
            outer = _hourglass_outer(self, h, t, np.linspace(0.0, 1.0, _N_AREA))
            poly = np.vstack([[0.0, 0.0], outer, [0.0, h + t]])
            x, y = poly[:, 0], poly[:, 1]
            enclosed = 0.5 * float(x @ np.roll(y, -1) - y @ np.roll(x, -1))
            return enclosed - self.area(h)
        return _corner_coefficient(self) * t * t + self.perimeter(h) * t

    def thickness(self, h: float, wall_q: float) -> float:
        """Wall thickness t giving the quarter wall area ``wall_q``."""
        c2, p = _corner_coefficient(self), self.perimeter(h)
        t = 2.0 * wall_q / (p + math.sqrt(p * p + 4.0 * c2 * wall_q))  # Steiner / mitred root
        if self.name != "hourglass":
            return t
        # the mitred hourglass has no closed form: bracket around the slot-like estimate
        return brentq(lambda s: self.wall_area(h, s) - wall_q, 0.25 * t, 2.0 * t, xtol=1e-15)

    def outer_extent(self, h: float, t: float) -> tuple[float, float]:
        """(largest x, largest y) of the tube surface."""
        if self.name == "hourglass":
            return float(_hourglass_outer(self, h, t, np.ones(1))[0, 0]), h + t
        return self.a + t, h + t

    def max_curvature(self, h: float) -> float:
        """Largest curvature of a concave part of the cavity wall (1/m); 0 if convex."""
        return 2.0 * self.a * (1.0 - self.w) / h**2 if self.name == "hourglass" else 0.0

    # -- boundary pieces for the mesh and plots -----------------------------------------
    def pieces(self, h: float, t: float) -> tuple[Piece, Piece]:
        a = self.a
        if self.name in ("slot", "hourglass"):
            # through-the-wall lines are normal to the wall except within CORNER_FAN * t of
            # the corner, where they fan out to the mitre (a wedge-free corner block)
            x_corner, _ = self.outer_extent(h, t)
            y_corner = _mitre_height(self, h, t)
            fan_side, fan_end = min(h, CORNER_FAN * t), min(a, CORNER_FAN * t)

            def side(s):
                y = s * h
                ramp = np.clip((y - (h - fan_side)) / fan_side, 0.0, 1.0)
                outer = _hourglass_outer(self, h, t, (y + ramp * (y_corner - h)) / y_corner)
                return np.column_stack([a * _x(self, h, y), y]), outer

            def end(s):
                x = a * (1.0 - s)
                ramp = np.clip((x - (a - fan_end)) / fan_end, 0.0, 1.0)
                outer = np.column_stack([x + ramp * (x_corner - a), np.full_like(s, h + t)])
                return np.column_stack([x, np.full_like(s, h)]), outer

            return side, end

        if self.name == "rounded_slot":
            straight, arc = h - a, a * SPLIT_ANGLE

            def on_circle(phi, dy):
                n = np.column_stack([np.cos(phi), np.sin(phi)])
                centre = np.column_stack([np.zeros_like(phi), dy])
                return centre + a * n, centre + (a + t) * n

            def side(s):
                ell = s * (straight + arc)  # arc length along the cavity wall
                phi = np.clip((ell - straight) / a, 0.0, None)
                return on_circle(phi, np.minimum(ell, straight))

            return side, lambda s: on_circle(
                SPLIT_ANGLE + s * (math.pi / 2 - SPLIT_ANGLE), np.full_like(s, straight)
            )

        def ellipse(theta):
            c, s_ = np.cos(theta), np.sin(theta)
            inner = np.column_stack([a * c, h * s_])
            n = np.column_stack([h * c, a * s_])
            return inner, inner + t * n / np.linalg.norm(n, axis=1, keepdims=True)

        theta_split = math.atan(h / a * math.tan(SPLIT_ANGLE))  # normal angle -> parameter
        return (
            lambda s: ellipse(s * theta_split),
            lambda s: ellipse(theta_split + s * (math.pi / 2 - theta_split)),
        )


def _corner_coefficient(shape: _Shape) -> float:
    """t^2 coefficient of the quarter offset area: 1 for a mitred right angle, pi/4 round."""
    return 1.0 if shape.name in ("slot", "hourglass") else math.pi / 4.0


def _x(shape: _Shape, h: float, y: NDArray[np.float64]) -> NDArray[np.float64]:
    """Square-ended side wall x(y) / a (quadratic bulge; 1 for the slot)."""
    return shape.w + (1.0 - shape.w) * (y / h) ** 2


def _dx(shape: _Shape, h: float, y: NDArray[np.float64]) -> NDArray[np.float64]:
    """d x(y) / dy of the square-ended side wall."""
    return 2.0 * shape.a * (1.0 - shape.w) * y / h**2


def _hourglass_outer(shape: _Shape, h: float, t: float, s: NDArray[np.float64]) -> NDArray[np.float64]:
    """Tube surface of the square-ended shapes: the side wall offset along its normal, for
    s in [0, 1] from y = 0 to the mitre corner where it meets the offset end y = h + t."""
    pts = _normal_offset(shape, h, t, np.asarray(s, dtype=float) * _mitre_height(shape, h, t))
    pts[np.asarray(s) == 1.0, 1] = h + t  # exact corner height
    return pts


def _normal_offset(shape: _Shape, h: float, t: float, y: NDArray[np.float64]) -> NDArray[np.float64]:
    """Square-ended side wall point at height y moved by t along its outward normal."""
    slope = _dx(shape, h, y)
    norm = np.sqrt(1.0 + slope**2)
    return np.column_stack([shape.a * _x(shape, h, y) + t / norm, y - t * slope / norm])


def _mitre_height(shape: _Shape, h: float, t: float) -> float:
    """Wall height y whose normal offset meets the offset end y = h + t (the mitre)."""
    if shape.w == 1.0:
        return h + t
    # the offset side passes y = h + t just above y = h (its slope is < 1)
    return brentq(
        lambda y: _normal_offset(shape, h, t, np.array([y]))[0, 1] - (h + t), h, h + 2.0 * t, xtol=1e-15
    )


def _pieces(section: CrossSection) -> tuple[Piece, Piece]:
    shape = _Shape(section.shape, section.half_gap, section.waist_ratio)
    return shape.pieces(section.cavity_half_height, section.wall_thickness)


# --------------------------------------------------------------------------- solve


def cross_section(cfg: GeometryConfig) -> CrossSection:
    """Solve the cavity height and tube wall thickness from the volume fractions.

    Parameters
    ----------
    cfg : GeometryConfig
        Cell size (m), cavity shape and gap (m), volume fractions, waist ratio.

    Returns
    -------
    CrossSection

    Raises
    ------
    SceneError
        If the cavity does not fit in the cell or the tube wall does not fit around it; the
        message names the keys, their values and the range that would fit.
    """
    H, W = cfg.cell_height, cfg.cell_width
    a = 0.5 * cfg.cavity_gap
    shape = _Shape(cfg.cavity_shape, a, cfg.waist_ratio if cfg.cavity_shape == "hourglass" else 1.0)
    cell_q = 0.25 * H * W
    where = (
        f"geometry.cavity_shape = {cfg.cavity_shape!r}, "
        f"geometry.cavity_gap = {cfg.cavity_gap:g} m, "
        f"geometry.cell_height = {H:g} m, geometry.cell_width = {W:g} m"
    )
    if a >= 0.5 * W:
        raise SceneError(
            f"geometry.cavity_gap = {cfg.cavity_gap:g} m must be < geometry.cell_width = {W:g} m"
        )

    area_q = cfg.fluid_volume_fraction * cell_q
    if shape.name == "rounded_slot" and area_q < shape.area(a):
        raise SceneError(
            f"geometry.fluid_volume_fraction = {cfg.fluid_volume_fraction:g} is too small for a "
            f"rounded slot ({where}): its two semicircular ends alone need "
            f"fluid_volume_fraction >= {shape.area(a) / cell_q:.4g}; use a smaller cavity_gap"
        )
    h = shape.half_height(area_q)
    if h >= 0.5 * H:
        raise SceneError(
            f"geometry.fluid_volume_fraction = {cfg.fluid_volume_fraction:g} gives a cavity "
            f"{2 * h:.4g} m tall, not shorter than the cell ({where}); the cavity fits for "
            f"fluid_volume_fraction < {shape.area(0.5 * H) / cell_q:.4g} at this gap, or widen "
            "geometry.cavity_gap"
        )

    t_limit = _max_thickness(shape, h, H, W)
    wall_q = cfg.tube_volume_fraction * cell_q
    wall_max = shape.wall_area(h, t_limit)
    if wall_q >= wall_max:
        raise SceneError(
            f"geometry.tube_volume_fraction = {cfg.tube_volume_fraction:g} does not fit around the "
            f"cavity of geometry.fluid_volume_fraction = {cfg.fluid_volume_fraction:g} ({where}"
            + (f", geometry.waist_ratio = {cfg.waist_ratio:g}" if shape.name == "hourglass" else "")
            + f"): the tube fits for tube_volume_fraction < {wall_max / cell_q:.4g}"
        )
    t = shape.thickness(h, wall_q)
    x_out, y_out = shape.outer_extent(h, t)

    sample = np.linspace(0.0, 1.0, _N_PLOT)
    pieces = shape.pieces(h, t)
    (side_in, side_out), (end_in, end_out) = (p(sample) for p in pieces)
    perimeter_q = shape.perimeter(h)
    return CrossSection(
        shape=shape.name,
        cell_height=H,
        cell_width=W,
        half_gap=a,
        waist_ratio=shape.w,
        cavity_half_height=h,
        wall_thickness=t,
        cavity_area=4.0 * area_q,
        cavity_perimeter=4.0 * perimeter_q,
        hydraulic_diameter=4.0 * area_q / perimeter_q,
        tube_area=4.0 * shape.wall_area(h, t),
        tube_outer_half_width=x_out,
        tube_outer_half_height=y_out,
        cavity_curve=np.vstack([side_in, end_in[1:]]),
        outer_curve=np.vstack([side_out, end_out[1:]]),
    )


def _max_thickness(shape: _Shape, h: float, H: float, W: float) -> float:
    """Largest wall thickness whose tube surface stays inside the cell (and, for a concave
    hourglass wall, whose offset does not fold over)."""
    limits = [0.5 * H - h]
    kappa = shape.max_curvature(h)
    if kappa > 0.0:
        limits.append(0.999 / kappa)  # the offset of a concave wall folds at t = 1/kappa
    t_cap = min(limits)
    x_room = 0.5 * W
    if shape.outer_extent(h, t_cap)[0] <= x_room:
        return t_cap
    return brentq(lambda t: shape.outer_extent(h, t)[0] - x_room, 0.0, t_cap, xtol=1e-15)
