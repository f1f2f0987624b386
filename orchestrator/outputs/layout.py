"""Names of what a run directory holds: one place for every file and folder name.

A run directory (``macfsi run/solid/case --out DIR``, or a sweep point) holds::

    scene.toml            the resolved scene (every default written out, SI)
    history.csv           one row per accepted step (orchestrator.outputs.history)
    summary.json          status, reason, steady-cycle figures (orchestrator.outputs.summary)
    hysteresis.png        the loop
    checkpoint/state.npz  everything needed to resume after the last accepted step
    checkpoint/step.json  a readable copy of the checkpoint's metadata
    solid.pvd, solid/     the solid's VTU series (3D model, dry cell)
    fluid/                the OpenFOAM case (3D model; its own names in foam_case.layout)
    slice_table.npz       the section table (slice model)
"""

from __future__ import annotations

from pathlib import Path

SCENE_FILE = "scene.toml"
HISTORY_FILE = "history.csv"
SUMMARY_FILE = "summary.json"
HYSTERESIS_FILE = "hysteresis.png"
CHECKPOINT_DIR = "checkpoint"
CHECKPOINT_FILE = "state.npz"
CHECKPOINT_META = "step.json"
SOLID_SERIES = "solid"
FLUID_DIR = "fluid"
SLICE_TABLE_FILE = "slice_table.npz"


def checkpoint_path(run_dir: str | Path) -> Path:
    """The checkpoint file of a run directory (it exists once a run has started)."""
    return Path(run_dir) / CHECKPOINT_DIR / CHECKPOINT_FILE
