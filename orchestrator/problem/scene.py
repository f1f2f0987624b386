"""Scenes: a TOML file (plus ``key.path=value`` overrides) -> validated frozen dataclasses.

Every field's unit, default and valid range is declared once, in the dataclasses below;
defaults are the reference study (``docs/reference-study.md``). Values are SI
inside the code; a scene file may write them with units (see :mod:`orchestrator.problem.units`).

Example
-------
>>> scene = load_scene("cases/default.toml", overrides=["fluid.mu=2.0", "numerics.mesh=coarse"])
>>> scene.fluid.mu
2.0
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import tomli_w

from orchestrator.problem.geometry import GeometryConfig, cross_section
from orchestrator.problem.units import to_si

from .fields import SceneError, choice, choices_of, integer, quantity
from .time_schemes import TIME_SCHEMES

MESH_LEVELS = ("draft", "coarse", "medium", "fine")
FIDELITIES = ("3d", "slice", "auto")
SOLID_DYNAMICS = ("quasi-static", "dynamic")
FLUID_INERTIA = ("auto", "transient", "quasi-steady")


@dataclass(frozen=True)
class TubeConfig:
    """Saint Venant-Kirchhoff tube wall."""

    E: float = quantity(2000e6, "Pa", 0.0, doc="Young's modulus")
    nu: float = quantity(0.35, "1", -1.0, 0.5, doc="Poisson's ratio")
    rho: float = quantity(1100.0, "kg/m^3", 0.0, doc="density")


@dataclass(frozen=True)
class MatrixConfig:
    """Nearly incompressible Neo-Hookean matrix."""

    G: float = quantity(10e6, "Pa", 0.0, doc="shear modulus")
    nu: float = quantity(0.4995, "1", -1.0, 0.5, doc="Poisson's ratio")
    rho: float = quantity(1100.0, "kg/m^3", 0.0, doc="density")


@dataclass(frozen=True)
class FluidConfig:
    """Incompressible Newtonian fluid in the cavity."""

    rho: float = quantity(970.0, "kg/m^3", 0.0, doc="density")
    mu: float = quantity(4.5, "Pa s", 0.0, doc="dynamic viscosity")


@dataclass(frozen=True)
class LoadingConfig:
    """Top-face displacement v(t) = (A/2)(1 - cos(omega t)), A = amplitude_ratio * H."""

    amplitude_ratio: float = quantity(-0.0125, "1", -0.5, 0.0, doc="A/H (compression: negative)")
    omega: float = quantity(20.0 * math.pi, "rad/s", 0.0, doc="angular frequency")


def _solid_elements() -> tuple[str, ...]:
    """The solid's element families, read when a value is checked (the scene loads no solver)."""
    return tuple(importlib.import_module("solid.discretisation").ELEMENTS)


@dataclass(frozen=True)
class NumericsConfig:
    mesh: str = choice("coarse", MESH_LEVELS, doc="mesh level")
    steps_per_cycle: int = integer(36, 4, doc="time steps per load cycle")
    cycles: float = quantity(
        1.5, "1", 0.0, doc="load cycles simulated (the last full one is the steady cycle)"
    )
    fidelity: str = choice("3d", FIDELITIES, doc="3d coupled run, slice model, or automatic")
    solid_dynamics: str = choice("quasi-static", SOLID_DYNAMICS, doc="solid time integration")
    time_scheme: str = choice(
        "bdf2",
        TIME_SCHEMES,
        doc="fluid time scheme: bdf2 (second order; OpenFOAM backward, the slice model's "
        "lubrication flow in BDF2) or euler (first order)",
    )
    fluid_inertia: str = choice(
        "auto",
        FLUID_INERTIA,
        doc="the fluid's unsteady inertia: transient (in OpenFOAM's ddt), quasi-steady (dropped; "
        "each Picard iterate starts from the last) or auto (quasi-steady at a small Womersley "
        "number: pi_groups.WOMERSLEY_QUASI_STEADY)",
    )
    vtu_interval: int = integer(1, 0, doc="write solid VTU and keep fluid fields every N steps (0: never)")
    tube_element: str = choice(
        "hex2", _solid_elements, doc="tube elements: hex1 trilinear, hexs2 20-node, hex2 27-node"
    )
    matrix_element: str = choice(
        "hex2",
        _solid_elements,
        doc="matrix elements, pressure condensed per element (P0 for hex1, P1 for hexs2 and hex2);"
        " the tube's, or hexs2 with a hex2 tube and hex2 with a hexs2 tube (their shared faces "
        "are constrained to the 20-node trace)",
    )

    def __post_init__(self):
        mixable = importlib.import_module("solid.discretisation").MIXABLE
        if self.matrix_element != self.tube_element and not {self.matrix_element, self.tube_element} <= set(
            mixable
        ):
            raise SceneError(
                f"numerics.matrix_element = {self.matrix_element!r} with numerics.tube_element = "
                f"{self.tube_element!r}: the two must be equal unless both are one of "
                f"{', '.join(mixable)}"
            )


def _coupling_registry(name: str) -> Callable[[], tuple[str, ...]]:
    """The keys of the registry ``orchestrator.coupling.<name>``, read when a value is
    checked: coupling/ builds on problem/, so problem/ must not import it at import time."""

    def names() -> tuple[str, ...]:
        return tuple(getattr(importlib.import_module("orchestrator.coupling"), name))

    return names


@dataclass(frozen=True)
class CouplingConfig:
    """Picard iterations of a time step: accelerator, convergence test and safeguards.

    The same object is the coupling's settings (``orchestrator.coupling.CouplingOptions``);
    made directly, it checks its fields as a scene does (:class:`SceneError`).
    """

    method: str = choice("iqn-ils", _coupling_registry("ACCELERATORS"), doc="Picard acceleration")
    convergence: str = choice(
        "relative-or-absolute",
        _coupling_registry("CONVERGENCE"),
        doc="convergence test (orchestrator.coupling.convergence)",
    )
    converge_on: str = choice(
        "interface",
        _coupling_registry("QUANTITY_SETS"),
        doc="quantities the relative test reads: x only, or all reported",
    )
    tolerance: float = quantity(
        1e-4, "1", 0.0, 1.0, doc="relative change |q_new - q_old| / |q_new| of each measured q"
    )
    relative_to: str = choice(
        "peak",
        ("iterate", "peak"),
        doc="what |r_x| is relative to: the iterate's |x~| (preCICE's), or the larger of it "
        "and the largest |x~| of the run's accepted steps",
    )
    absolute_tolerance: float = quantity(
        0.0, "m", 0.0, lo_open=False, doc="absolute residual norm of x (0: relative only)"
    )
    max_iterations: int = integer(50, 1, doc="Picard iterations per time step")
    relaxation: float = quantity(
        0.5, "1", 0.0, 1.0, hi_open=False, doc="constant factor / Aitken's first / IQN-ILS's first step"
    )
    reuse_steps: int = integer(8, 0, doc="IQN-ILS: past time steps whose columns are reused")
    max_columns: int = integer(50, 1, doc="IQN-ILS: most secant columns in one estimate")
    filter_limit: float = quantity(
        1e-3,
        "1",
        0.0,
        1.0,
        doc="IQN-ILS QR2 filter: drop a column whose part orthogonal to the newer ones is < limit x its norm",
    )
    reuse_reset_factor: float = quantity(
        10.0,
        "1",
        1.0,
        lo_open=False,
        doc="IQN-ILS: when reused columns make |r| grow more "
        "than this, drop them if they predict the newest secant pair worse than none",
    )
    divergence_factor: float = quantity(1e4, "1", 1.0, doc="stop when |r| exceeds this x the first |r|")
    predictor_order: int = integer(2, 0, 2, doc="first iterate: extrapolation order in time")
    inadmissible_strikes: int = integer(3, 1, doc="stop after this many refused estimates in a row")

    def __post_init__(self):
        for f in fields(self):
            _check_field(f"coupling.{f.name}", getattr(self, f.name), f.metadata)
        if self.convergence == "absolute" and self.absolute_tolerance <= 0:
            raise SceneError(
                "coupling.absolute_tolerance = 0 must be > 0 for coupling.convergence = 'absolute'"
            )


@dataclass(frozen=True)
class Scene:
    """A complete, validated scene (SI units)."""

    name: str = "default"
    geometry: GeometryConfig = field(default_factory=GeometryConfig)
    tube: TubeConfig = field(default_factory=TubeConfig)
    matrix: MatrixConfig = field(default_factory=MatrixConfig)
    fluid: FluidConfig = field(default_factory=FluidConfig)
    loading: LoadingConfig = field(default_factory=LoadingConfig)
    numerics: NumericsConfig = field(default_factory=NumericsConfig)
    coupling: CouplingConfig = field(default_factory=CouplingConfig)

    @property
    def amplitude(self) -> float:
        """A, the peak top-face displacement of the whole cell (m, negative)."""
        return self.loading.amplitude_ratio * self.geometry.cell_height

    @property
    def model_volume(self) -> float:
        """Volume of the modelled quarter cross-section x half length (m^3)."""
        g = self.geometry
        return 0.25 * g.cell_width * g.cell_height * g.tube_half_length

    @property
    def period(self) -> float:
        """Load period 2 pi / omega (s)."""
        return 2.0 * math.pi / self.loading.omega

    @property
    def time_step(self) -> float:
        """dt = period / steps_per_cycle (s)."""
        return self.period / self.numerics.steps_per_cycle

    @property
    def n_steps(self) -> int:
        """Number of time steps in the run."""
        return int(round(self.numerics.cycles * self.numerics.steps_per_cycle))

    def top_displacement(self, t: float) -> float:
        """Prescribed y-displacement of the modelled top face y = H/2 (m).

        The quarter model's top face moves by v(t) = (A/2)(1 - cos(omega t)), so the
        engineering strain v / (H/2) runs between 0 and 2|A|/H.
        """
        return 0.5 * self.amplitude * (1.0 - math.cos(self.loading.omega * t))


SECTIONS: dict[str, type] = {
    f.name: f.default_factory for f in fields(Scene) if f.default_factory is not dataclasses.MISSING
}


def _range_text(meta: Mapping[str, Any]) -> str:
    lo, hi = meta.get("lo"), meta.get("hi")
    left = "-inf" if lo is None else f"{lo:g}"
    right = "inf" if hi is None else f"{hi:g}"
    lb = "(" if lo is None or meta["lo_open"] else "["
    rb = ")" if hi is None or meta["hi_open"] else "]"
    return f"{lb}{left}, {right}{rb}"


def _check_field(key: str, value: Any, meta: Mapping[str, Any]) -> Any:
    """Convert one raw value to its SI type and check its range."""
    if "choices" in meta:
        if value not in choices_of(meta):
            raise SceneError(f"{key} = {value!r} is not one of {', '.join(choices_of(meta))}")
        return value
    if meta.get("integer"):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            raise SceneError(f"{key} = {value!r} must be an integer in {_range_text(meta)}")
    else:
        try:
            value = to_si(value, meta["unit"], key)
        except ValueError as exc:
            raise SceneError(str(exc)) from None
    lo, hi = meta.get("lo"), meta.get("hi")
    bad_lo = lo is not None and (value <= lo if meta["lo_open"] else value < lo)
    bad_hi = hi is not None and (value >= hi if meta["hi_open"] else value > hi)
    if bad_lo or bad_hi or (isinstance(value, float) and not math.isfinite(value)):
        unit = "" if meta["unit"] == "1" else f" {meta['unit']}"
        raise SceneError(f"{key} = {value!r}{unit} is outside the valid range {_range_text(meta)}{unit}")
    return value


def _parse_override(text: str) -> tuple[str, Any]:
    """``"fluid.mu=2.0"`` -> ("fluid.mu", 2.0); the value is read as TOML, else as a string."""
    if "=" not in text:
        raise SceneError(f"override {text!r} is not of the form key.path=value")
    key, raw = (s.strip() for s in text.split("=", 1))
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key, value


def set_key(raw: dict[str, Any], key: str, value: Any) -> None:
    """Put ``value`` at the dotted scene key ``key`` ("name" or "section.name") of ``raw``."""
    parts = key.split(".")
    if len(parts) == 1:
        raw[key] = value
    elif len(parts) == 2:
        section = raw.setdefault(parts[0], {})
        if not isinstance(section, dict):
            raise SceneError(f"{key}: {parts[0]} is not a section")
        section[parts[1]] = value
    else:
        raise SceneError(f"{key}: scene keys are section.name (two levels)")


def scene_from_dict(data: Mapping[str, Any], overrides: Sequence[str] = ()) -> Scene:
    """Build a validated :class:`Scene` from nested raw values and ``key.path=value`` overrides.

    Raises
    ------
    SceneError
        Unknown key, bad type, out-of-range value or an infeasible geometry.
    """
    raw: dict[str, Any] = {k: (dict(v) if isinstance(v, Mapping) else v) for k, v in data.items()}
    for text in overrides:
        key, value = _parse_override(text)
        try:
            set_key(raw, key, value)
        except SceneError as exc:
            raise SceneError(f"override {text!r}: {exc}") from None

    kwargs: dict[str, Any] = {}
    for name, value in raw.items():
        if name == "name":
            if not isinstance(value, str) or not value:
                raise SceneError(f"name = {value!r} must be a non-empty string")
            kwargs["name"] = value
            continue
        if name not in SECTIONS:
            valid = ", ".join(["name", *SECTIONS])
            raise SceneError(f"unknown scene key {name!r}; valid top-level keys: {valid}")
        if not isinstance(value, Mapping):
            raise SceneError(f"{name} must be a table of keys, got {value!r}")
        cls = SECTIONS[name]
        known = {f.name: f for f in fields(cls)}
        section: dict[str, Any] = {}
        for key, item in value.items():
            if key not in known:
                raise SceneError(
                    f"unknown scene key {name}.{key}; valid keys in [{name}]: {', '.join(known)}"
                )
            section[key] = _check_field(f"{name}.{key}", item, known[key].metadata)
        kwargs[name] = cls(**section)
    scene = Scene(**kwargs)
    _check_consistency(scene)
    return scene


def _check_consistency(scene: Scene) -> None:
    """Cross-field checks that single ranges cannot express."""
    g = scene.geometry
    total = g.tube_volume_fraction + g.fluid_volume_fraction
    if total >= 1.0:
        raise SceneError(
            f"geometry.tube_volume_fraction + geometry.fluid_volume_fraction = {total:g} must be "
            "< 1 so that the tube lies inside the cell"
        )
    if g.cavity_gap >= g.cell_width:
        raise SceneError(
            f"geometry.cavity_gap = {g.cavity_gap:g} m must be < geometry.cell_width = {g.cell_width:g} m"
        )
    # The shape solver checks that cavity and tube fit (it names the keys that do not).
    cross_section(g)
    if scene.n_steps < 1:
        raise SceneError(
            f"numerics.cycles = {scene.numerics.cycles:g} gives no time step at "
            f"numerics.steps_per_cycle = {scene.numerics.steps_per_cycle}"
        )


def load_scene(path: str | Path, overrides: Sequence[str] = ()) -> Scene:
    """Read a TOML scene file, apply overrides and validate (before any expensive work)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise SceneError(f"scene file {path} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"scene file {path} is not valid TOML: {exc}") from None
    return scene_from_dict(data, overrides)


def scene_to_dict(scene: Scene) -> dict[str, Any]:
    """Every value of the scene, defaults included, as plain SI numbers and strings."""
    return dataclasses.asdict(scene)


def write_scene(scene: Scene, path: str | Path) -> Path:
    """Write the resolved scene (every default written out, SI units) as TOML."""
    path = Path(path)
    header = "# Resolved macfsi scene: every value in SI units (m, Pa, kg/m^3, Pa s, rad/s).\n"
    path.write_text(header + tomli_w.dumps(scene_to_dict(scene)))
    return path


def describe_keys() -> str:
    """A table of every scene key with its unit, default and valid range (for ``--help``)."""
    lines = []
    for section, cls in SECTIONS.items():
        for f in fields(cls):
            meta = f.metadata
            valid = ", ".join(choices_of(meta)) if "choices" in meta else _range_text(meta)
            unit = meta.get("unit", "")
            unit = "" if unit in ("1", "") else unit
            lines.append(
                f"{section}.{f.name:<22} {str(f.default):<12} {unit:<7} {valid:<16} {meta.get('doc', '')}"
            )
    return "\n".join(lines)
