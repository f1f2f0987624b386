"""Strict JSON for every report: NaN and infinity have no JSON spelling."""

import json
import math

import numpy as np

from orchestrator.outputs.json_values import json_safe


def test_nan_and_infinity_become_null_and_numpy_numbers_python_ones():
    value = {"a": [1.0, math.nan, np.float64(2.5)], 3: (np.int64(4), -math.inf), "s": "x"}
    safe = json_safe(value)
    assert safe == {"a": [1.0, None, 2.5], "3": [4, None], "s": "x"}
    assert type(safe["3"][0]) is int and type(safe["a"][2]) is float
    json.dumps(safe, allow_nan=False)  # strict JSON


def test_a_baseline_keeps_infinity_apart_from_nan():
    assert json_safe([math.inf, -math.inf, math.nan], infinite_as_text=True) == ["inf", "-inf", None]
