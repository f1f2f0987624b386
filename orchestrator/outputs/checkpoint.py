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


def save_checkpoint(run_dir: str | Path, arrays: Mapping[str, np.ndarray], meta: Mapping[str, Any]) -> Path:
    """Replace the checkpoint of ``run_dir`` by ``arrays`` and ``meta`` (JSON-serialisable)."""
    if _META in arrays:
        raise ValueError(f"checkpoint array name {_META!r} is reserved for the metadata")
    folder = Path(run_dir) / CHECKPOINT_DIR
    folder.mkdir(parents=True, exist_ok=True)
    text = json.dumps(dict(meta), default=float)
    tmp = folder / ("tmp." + CHECKPOINT_FILE)
    payload: dict[str, Any] = {**arrays, _META: np.array(text)}
    np.savez(tmp, **payload)
    os.replace(tmp, folder / CHECKPOINT_FILE)
    tmp_meta = folder / ("tmp." + CHECKPOINT_META)
    tmp_meta.write_text(text + "\n")
    os.replace(tmp_meta, folder / CHECKPOINT_META)
    return folder / CHECKPOINT_FILE


def load_checkpoint(run_dir: str | Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The arrays and metadata of the checkpoint of ``run_dir``.

    Raises
    ------
    FileNotFoundError
        ``run_dir`` has no checkpoint.
    """
    with np.load(checkpoint_path(run_dir)) as data:
        arrays = {k: data[k] for k in data.files if k != _META}
        meta = json.loads(str(data[_META]))
    return arrays, meta
