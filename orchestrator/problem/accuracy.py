"""The expected error of a run's Sigma, as the trade study measured it.

``bench/tradeoff.py --write-table`` runs every option (model, mesh level, steps per
cycle, coupling tolerance) at three scenes of the reference cell (omega*mu = 10 pi,
90 pi and 200 pi Pa) and measures its Sigma against each scene's *extrapolated* 3D value
(a ``macfsi converge`` mesh study of the 3D model). It writes :data:`TABLE_FILE` next to
this module; :func:`expected_error` looks a scene up in it, and every run's
``summary.json`` carries the answer under ``expected_error``.

An entry says how far the option's Sigma was from the converged 3D value at the
measured scenes (the largest ``|Sigma / Sigma_ref - 1|`` of them) and how uncertain
that reference is itself (its GCI band, relative). It *applies* to a scene of the
measured cell (geometry, materials and amplitude as measured) whose omega*mu lies
within the measured range; for any other scene it is reported with ``applies = false``
and the reason.
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from orchestrator.problem.scene import Scene, scene_to_dict

#: The measured table (written by ``python3 bench/tradeoff.py --write-table``).
TABLE_FILE = Path(__file__).with_name("model_errors.json")
#: The scene sections whose keys define "the measured cell" (with :data:`CELL_KEYS`):
#: an option's error is known for this cell only.
CELL_SECTIONS = ("geometry", "tube", "matrix")
CELL_KEYS = ("fluid.rho", "loading.amplitude_ratio")
#: Relative slack on the omega*mu range and on float keys (text round-off of the table).
_RTOL = 1e-9


def option_key(scene: Scene) -> dict[str, Any]:
    """What identifies a run's option in the table: model, mesh, steps per cycle, time
    scheme, elements, and the coupling tolerance of a 3D run (None for the slice model).
    ``numerics.fidelity`` must be resolved (not ``auto``)."""
    n = scene.numerics
    return {
        "model": n.fidelity,
        "mesh": n.mesh,
        "steps": n.steps_per_cycle,
        "time_scheme": n.time_scheme,
        "tube_element": n.tube_element,
        "matrix_element": n.matrix_element,
        "tolerance": scene.coupling.tolerance if n.fidelity == "3d" else None,
    }


def cell_keys(scene: Scene) -> dict[str, Any]:
    """The flat ``section.key`` values that define the measured cell (see the module docstring)."""
    data = scene_to_dict(scene)
    out = {f"{s}.{k}": v for s in CELL_SECTIONS for k, v in data[s].items()}
    for dotted in CELL_KEYS:
        section, key = dotted.split(".")
        out[dotted] = data[section][key]
    return out


def omega_mu(scene: Scene) -> float:
    """omega * mu (Pa), the group Sigma depends on in the creeping regime."""
    return scene.loading.omega * scene.fluid.mu


@dataclass(frozen=True)
class ExpectedError:
    """An option's measured Sigma error (see the module docstring).

    Attributes
    ----------
    option : str
        The option's label in the table (e.g. ``slice-coarse-s36``).
    sigma : float
        Largest ``|Sigma / Sigma_ref - 1|`` over the measured scenes (1).
    per_scene : dict
        Scene name -> signed ``Sigma / Sigma_ref - 1`` (1).
    reference_uncertainty : float
        Largest relative uncertainty (GCI band) of the scenes' references (1): an error
        below it is not resolved by the study.
    omega_mu_range : tuple of float
        The measured scenes' smallest and largest omega*mu (Pa).
    applies : bool
        Whether the scene is the measured cell with omega*mu in that range.
    why : str
        What differs when it does not apply; empty otherwise.
    source : str
        How the table was made (command, commit, date).
    """

    option: str
    sigma: float
    per_scene: dict[str, float]
    reference_uncertainty: float
    omega_mu_range: tuple[float, float]
    applies: bool
    why: str
    source: str

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["omega_mu_range"] = list(self.omega_mu_range)
        return d

    def describe(self) -> str:
        """One line for a run's output."""
        scope = "" if self.applies else f" (measured at another scene: {self.why})"
        return (
            f"expected Sigma error {self.sigma:.2%} against the extrapolated 3D value "
            f"(largest of {len(self.per_scene)} scenes; the reference itself +- "
            f"{self.reference_uncertainty:.2%}){scope}"
        )


@functools.cache
def _table(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        return None


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        return math.isclose(a, b, rel_tol=_RTOL, abs_tol=0.0)
    return a == b


def expected_error(scene: Scene, table: Mapping[str, Any] | None = None) -> ExpectedError | None:
    """The measured error of ``scene``'s option, or None when the table has no such option.

    Parameters
    ----------
    scene : Scene
        With ``numerics.fidelity`` resolved (``3d`` or ``slice``).
    table : mapping, optional
        The table's content; default: :data:`TABLE_FILE` (None if it does not exist).
    """
    table = _table(TABLE_FILE) if table is None else table
    if not table:
        return None
    key = option_key(scene)
    row = next((o for o in table["options"] if all(_same(o.get(k), v) for k, v in key.items())), None)
    if row is None or not row["errors"]:
        return None
    scenes = table["scenes"]
    measured = [scenes[name]["omega_mu"] for name in row["errors"]]
    lo, hi = min(measured), max(measured)
    reasons = [
        f"{k} = {v!r} (measured: {table['cell'][k]!r})"
        for k, v in cell_keys(scene).items()
        if k in table["cell"] and not _same(v, table["cell"][k])
    ]
    om = omega_mu(scene)
    if not lo * (1 - _RTOL) <= om <= hi * (1 + _RTOL):
        reasons.append(f"omega*mu = {om:.4g} Pa outside the measured {lo:.4g}-{hi:.4g} Pa")
    return ExpectedError(
        option=row["label"],
        sigma=max(abs(e) for e in row["errors"].values()),
        per_scene=dict(row["errors"]),
        reference_uncertainty=max(
            scenes[name]["reference"]["relative_uncertainty"] for name in row["errors"]
        ),
        omega_mu_range=(lo, hi),
        applies=not reasons,
        why="; ".join(reasons),
        source=table["source"],
    )
