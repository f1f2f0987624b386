"""The checkpoint of a run: arrays and JSON metadata in one atomically replaced file.

A kill at any moment leaves either the previous checkpoint or the new one, never a mix:
the file is written beside its final name and moved over it (``os.replace``). The
metadata is also written as ``step.json`` for people; the run reads only ``state.npz``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from orchestrator.outputs.layout import CHECKPOINT_DIR, CHECKPOINT_FILE, CHECKPOINT_META, checkpoint_path

_META = "meta"
#: Bump when what a checkpoint holds changes: older checkpoints are refused, not misread.
# 3: the solid keeps its nodal forces on every node; 4: quadratic hexes over two z layers;
# 5: the slice model keeps the state one step back (BDF2)
CHECKPOINT_FORMAT = 5


class CheckpointError(Exception):
    """A checkpoint that this run cannot resume from (other model, older format, damaged)."""


def save_checkpoint(
    run_dir: str | Path, model: str, arrays: Mapping[str, np.ndarray], meta: Mapping[str, Any]
) -> Path:
    """Replace the checkpoint of ``run_dir`` by ``arrays`` and ``meta`` (JSON-serialisable)
    of a run of ``model`` (``"3d"``, ``"slice"``)."""
    if _META in arrays:
        raise ValueError(f"checkpoint array name {_META!r} is reserved for the metadata")
    folder = Path(run_dir) / CHECKPOINT_DIR
    folder.mkdir(parents=True, exist_ok=True)
    text = json.dumps({"format": CHECKPOINT_FORMAT, "model": model, **meta}, default=float)
    tmp = folder / ("tmp." + CHECKPOINT_FILE)
    payload: dict[str, Any] = {**arrays, _META: np.array(text)}
    np.savez(tmp, **payload)
    os.replace(tmp, folder / CHECKPOINT_FILE)
    tmp_meta = folder / ("tmp." + CHECKPOINT_META)
    tmp_meta.write_text(text + "\n")
    os.replace(tmp_meta, folder / CHECKPOINT_META)
    return folder / CHECKPOINT_FILE


def load_checkpoint(run_dir: str | Path, model: str) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The arrays and metadata of the checkpoint of ``run_dir``, written by a ``model`` run.

    Raises
    ------
    FileNotFoundError
        ``run_dir`` has no checkpoint.
    CheckpointError
        The checkpoint is of another model or format, or cannot be read.
    """
    path = checkpoint_path(run_dir)
    try:
        with np.load(path) as data:
            arrays = {k: data[k] for k in data.files if k != _META}
            meta = json.loads(str(data[_META]))
    except FileNotFoundError:
        raise
    except (OSError, KeyError, ValueError) as exc:
        raise CheckpointError(f"{path} cannot be read ({exc}); run again without --resume") from exc
    found = (meta.get("format"), meta.get("model"))
    if found != (CHECKPOINT_FORMAT, model):
        raise CheckpointError(
            f"{path} is a checkpoint of format {found[0]} of a {found[1]!r} run; this "
            f"{model!r} run resumes from format {CHECKPOINT_FORMAT}: run again without --resume"
        )
    return arrays, meta
