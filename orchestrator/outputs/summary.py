"""Post-processing of a run directory: the hysteresis plot and the summary figures."""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from orchestrator.outputs.energy import CYCLE_CHANGE_WARNING, cycle_change, cycle_energy, steady_cycle
from orchestrator.outputs.layout import HYSTERESIS_FILE, SUMMARY_FILE
from orchestrator.problem.scene import Scene
from orchestrator.problem.time_schemes import history_rates

log = logging.getLogger(__name__)


def _finite_max(values: np.ndarray) -> float:
    values = np.asarray(values, float)
    values = values[np.isfinite(values)]
    return float(values.max()) if values.size else float("nan")


#: Bound on a step's |exit flow - the solid cavity's volume loss rate|, share of the run's
#: peak exit flow (issue 12's). On the default point, coarse, 36 steps: 3.9e-3 at coupling
#: tolerance 1e-4 (the fluid's polygonal wall against the solid's curved faces; medium
#: 0.9e-3), 1.65e-2 at 1e-3, where a step accepted after one iteration leaves the fluid
#: on the predicted wall (docs/solver-facts.md).
FLOW_BALANCE_WARNING = 5e-3


def flow_balance(scene: Scene, h: Mapping[str, np.ndarray], scheme: str) -> dict[str, Any]:
    """The run's worst step of the mass balance: exit flow against the solid cavity's
    volume loss rate in the differences ``scheme`` (the fluid's), as a share of the peak
    exit flow.

    An incompressible fluid leaves the cavity as fast as the cavity shrinks, so the two
    differ only by the coupling's residual and by the fluid's wall not being the solid's
    curved cavity wall. Empty for a history without both columns or a step.
    """
    if "exit_flow_rate" not in h or "cavity_volume" not in h or len(h["t"]) < 2:
        return {}
    q = np.asarray(h["exit_flow_rate"][1:], float)
    peak = float(np.max(np.abs(q)))
    if not peak > 0:
        return {}
    loss = -history_rates(scheme, h["cavity_volume"], scene.time_step)
    error = np.abs(q - loss) / peak
    k = int(np.nanargmax(error))
    worst = float(error[k])
    at = {"step": int(h["step"][k + 1]), "omega_t": float(h["omega_t"][k + 1])}
    if worst > FLOW_BALANCE_WARNING:
        log.warning(
            "mass balance: in step %d the exit flow misses the solid cavity's volume rate by "
            "%.2g of the peak flow (bound %g): tighten coupling.tolerance (%g) or refine the mesh",
            at["step"],
            worst,
            FLOW_BALANCE_WARNING,
            scene.coupling.tolerance,
        )
    return {"flow_balance_error": worst, "flow_balance_at": at}


def cycle_figures(scene: Scene, h: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """Efficiency and peak values over the steady (last full) cycle of a history.

    Energies are per unit cell volume (J/m^3); see :mod:`orchestrator.outputs.energy`.
    """
    ce = cycle_energy(h["t"], h["strain"], h["stress_avg"], scene.period)
    cyc = steady_cycle(h["t"], scene.period)
    out: dict[str, Any] = {
        "efficiency": ce.efficiency,
        "energy_dissipated": ce.energy_dissipated,
        "energy_input": ce.energy_input,
        "energy_units": "J/m^3 of cell volume",
        "steady_cycle": [ce.t_start, ce.t_end],
        # what is left of the start-up transient (nan below 1.25 cycles)
        "efficiency_cycle_change": cycle_change(h["t"], h["strain"], h["stress_avg"], scene.period),
    }
    if out["efficiency_cycle_change"] > CYCLE_CHANGE_WARNING:
        log.warning(
            "Sigma moved by %.2g from the cycle a quarter period earlier: the start-up "
            "transient has not died out (more numerics.cycles)",
            out["efficiency_cycle_change"],
        )
    if "fluid_work" in h:
        # Over the cycle the boundary work goes into the fluid or into stored energy.
        volume = scene.model_volume
        i0, i1 = cyc.start, len(h["t"]) - 1
        to_fluid = (h["fluid_work"][i1] - h["fluid_work"][i0]) / volume
        stored = (h["strain_energy"][i1] - h["strain_energy"][i0]) / volume
        out["fluid_dissipation"] = to_fluid
        out["energy_balance_error"] = (ce.energy_dissipated - stored - to_fluid) / ce.energy_input
    for key, col in (
        ("max_p_center", "p_center"),
        ("max_v_exit", "v_exit"),
        ("closure_mid", "closure_mid"),
        ("closure_exit", "closure_exit"),
    ):
        if col in h:
            out[key] = _finite_max(h[col][cyc])
    return out


def finish_summary(
    scene: Scene, h: Mapping[str, np.ndarray], out: Path, summary: dict, model: str = "", plot: bool = True
) -> dict:
    """Add the steady-cycle figures of a run's history to ``summary`` (or, with less than
    one full cycle, ``efficiency = nan`` and a note), with ``plot`` plot its hysteresis loop
    (titled with ``model`` when given) and write ``summary.json``."""
    try:
        summary |= cycle_figures(scene, h)
        title = f"{scene.name} ({model}): Sigma = {summary['efficiency']:.4f}" if model else None
        if plot:
            plot_hysteresis(scene, h, Path(out) / HYSTERESIS_FILE, title=title)
    except ValueError as exc:  # less than one full cycle
        summary["efficiency"] = float("nan")
        summary["note"] = str(exc)
    write_summary(out, summary)
    return summary


def write_summary(out: Path, summary: Mapping[str, Any]) -> Path:
    """Write ``summary.json`` atomically."""
    path = Path(out) / SUMMARY_FILE
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(summary, indent=2, default=float) + "\n")
    os.replace(tmp, path)
    return path


def plot_hysteresis(scene: Scene, h: Mapping[str, np.ndarray], path: Path, title: str | None = None) -> Path:
    """Average stress vs engineering strain: the whole history faint, the steady cycle bold."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cyc = steady_cycle(h["t"], scene.period)
    strain, stress = -np.asarray(h["strain"]), -np.asarray(h["stress_avg"]) / 1e6
    fig, ax = plt.subplots(figsize=(5.5, 4.2), dpi=120)
    # fixed margins: tight_layout draws the figure twice, a third of a cached slice run
    fig.subplots_adjust(left=0.13, right=0.97, bottom=0.12, top=0.92)
    ax.plot(strain, stress, color="0.75", lw=1, label="whole run")
    ax.plot(strain[cyc], stress[cyc], "o-", color="C0", ms=3, lw=1.5, label="steady cycle")
    ax.set_xlabel("compressive engineering strain  -v/(H/2)")
    ax.set_ylabel("compressive average top stress (MPa)")
    ce = cycle_energy(h["t"], h["strain"], h["stress_avg"], scene.period)
    ax.set_title(title or f"{scene.name}: Sigma = {ce.efficiency:.4f}")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left")
    fig.savefig(path)
    plt.close(fig)
    return Path(path)
