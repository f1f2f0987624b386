"""Values for strict JSON (RFC 8259 has no NaN or infinity), one rule for every report."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np


def json_safe(value: Any, infinite_as_text: bool = False) -> Any:
    """``value`` with NaN as None, numpy scalars as Python numbers and, recursively, mappings
    (keys as ``str``), lists and tuples (as lists); +-infinity as None, or as ``"inf"`` /
    ``"-inf"`` with ``infinite_as_text`` (a baseline that must tell infinity from NaN)."""
    if isinstance(value, Mapping):
        return {str(k): json_safe(v, infinite_as_text) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v, infinite_as_text) for v in value]
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, (float, np.floating)):
        x = float(value)
        if math.isfinite(x):
            return x
        return str(x) if infinite_as_text and not math.isnan(x) else None
    return value
