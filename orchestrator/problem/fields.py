"""Declared scene fields: each with its SI unit, default and valid range, in one place.

The config dataclasses of :mod:`orchestrator.problem.scene` and
:mod:`orchestrator.problem.geometry` declare their fields with these helpers;
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import field
from typing import Any


class SceneError(ValueError):
    """Invalid scene: the message names the key, the value and the valid range."""


def quantity(
    default: Any,
    unit: str = "1",
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = True,
    hi_open: bool = True,
    doc: str = "",
) -> Any:
    """A numeric field with its SI unit and valid range (open bounds by default)."""
    return field(
        default=default, metadata=dict(unit=unit, lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open, doc=doc)
    )


def choice(default: str, choices: Sequence[str] | Callable[[], Sequence[str]], doc: str = "") -> Any:
    """A string field with its valid names; ``choices`` may be a callable that returns them
    when a value is checked (a registry of a package the declaring module must not import)."""
    return field(
        default=default, metadata=dict(choices=choices if callable(choices) else tuple(choices), doc=doc)
    )


def choices_of(meta: Any) -> tuple[str, ...]:
    """The valid names of a :func:`choice` field's metadata."""
    names = meta["choices"]
    return tuple(names()) if callable(names) else names


def integer(default: int, lo: int, hi: int | None = None, doc: str = "") -> Any:
    return field(
        default=default,
        metadata=dict(integer=True, lo=lo, hi=hi, lo_open=False, hi_open=False, unit="1", doc=doc),
    )
