"""Section tables shared across runs and sweep points: a versioned, content-addressed cache.

A slice run's section table (:class:`orchestrator.models.slice.SectionTable`) depends on
the section (geometry, tube, matrix, mesh level, elements: :func:`section_key`) and on the
grid's ranges in top displacement ``v`` and pressure ``p``; not on omega or mu. The ranges
are quantised, so that runs whose needs differ a little share a table:

``v`` range
    ``H 2^k / 1024`` (signed as the amplitude), the smallest at or above the run's
    amplitude: 1 to 2 times the amplitude (the grid's 9 points then span 4.5 to 8 of their
    intervals over the run's range).
``p`` range
    ``P0 4^n`` with ``P0 = 1e-3 G_matrix``, the smallest at or above the run's need
    (:data:`~orchestrator.models.slice.PRESSURE_MARGIN` x its estimated peak pressure, a
    bound): 1 to 4 times the estimated peak. A run whose pressure leaves its table moves to
    the next level, the range times 4, which other runs then share.

Measured (the default scene's slice run, draft, against the run-specific ranges of 1.6 x
the estimated peak and the amplitude itself): a p range of 6.4 x the peak moves Sigma by
4e-9 (relative), a v range of 2 x the amplitude by 2.5e-7 and the peak closure by 1e-4.
The slice model's own mesh and model errors are 1e-2, so the quantisation costs nothing a
run can show; it lets the omega*mu values of an efficiency map at one amplitude share a few
tables instead of building one each. A ratio of 16 between p levels was tried and
rejected: the top level reached 25 x the need, where section solves fail (9 of 63 points
of the closing regression case's table) and the filled values move the closure.

A table is a file ``<digest>.npz`` in the cache directory, its digest the SHA-256 of its
key (JSON: the section key, both ranges, the grid sizes, ``TABLE_VERSION`` and a
fingerprint of the solver's source, :func:`code_fingerprint`); the file also holds the
key, so a digest collision or a table of other code is never used. Builds take a lock on
``<digest>.lock`` (``fcntl``): concurrent workers that need one table wait for the one
building it and then read it; writes are atomic (temporary file + ``os.replace``), so a
killed build leaves no partial table. The cache is :envvar:`MACFSI_TABLE_CACHE` if set
(``off`` disables it: every run builds its own table), else
``$XDG_CACHE_HOME/macfsi/section_tables`` (``~/.cache/...``). A cached table is the same
file a fresh build writes, so a run that reuses it gives identical results.
"""

from __future__ import annotations

import contextlib
import fcntl
import functools
import hashlib
import json
import logging
import math
import os
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from orchestrator.models.slice import SectionTable
    from orchestrator.problem.scene import Scene

log = logging.getLogger(__name__)

CACHE_ENV = "MACFSI_TABLE_CACHE"
#: v ranges are H 2^k / V_DIVISIONS.
V_DIVISIONS = 1024
#: p ranges are P_UNIT_OF_G x matrix.G x P_RATIO^n.
P_UNIT_OF_G = 1e-3
P_RATIO = 4.0


def cache_dir() -> Path | None:
    """The cache directory, or None when :envvar:`MACFSI_TABLE_CACHE` is ``off``."""
    value = os.environ.get(CACHE_ENV)
    if value is not None:
        return None if value.strip().lower() in ("off", "0", "none", "") else Path(value)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "macfsi" / "section_tables"


def section_key(scene: Scene) -> dict:
    """What a cross-section depends on: geometry, tube, matrix, mesh level and elements."""
    from orchestrator.problem.scene import scene_to_dict

    d = scene_to_dict(scene)
    n = scene.numerics
    return {k: d[k] for k in ("geometry", "tube", "matrix")} | {
        "mesh": n.mesh,
        "tube_element": n.tube_element,
        "matrix_element": n.matrix_element,
    }


def v_range(scene: Scene) -> float:
    """The table's top-displacement range (m): the smallest H 2^k / 1024 >= |amplitude|."""
    h, a = scene.geometry.cell_height, scene.amplitude
    k = math.ceil(math.log2(abs(a) / h * V_DIVISIONS) - 1e-12)
    return math.copysign(h * 2.0**k / V_DIVISIONS, a)


def p_level(scene: Scene, p_needed: float) -> int:
    """The smallest level n with P0 4^n >= ``p_needed`` (Pa)."""
    p0 = P_UNIT_OF_G * scene.matrix.G
    return max(0, math.ceil(math.log(p_needed / p0) / math.log(P_RATIO) - 1e-12))


def p_range(scene: Scene, level: int) -> float:
    """The pressure range (Pa) of level ``level``: P0 4^level."""
    return P_UNIT_OF_G * scene.matrix.G * P_RATIO**level


#: The modules a section's values come from (relative to the repository): their source
#: text is part of every key, so a changed solver never reads a table of the old one
#: (feasibility.py: the cached dry ramps).
SOURCES = (
    "solid",
    "orchestrator/models/feasibility.py",
    "orchestrator/models/slice.py",
    "orchestrator/models/solid_cell.py",
    "orchestrator/problem/mesh.py",
    "orchestrator/problem/geometry.py",
)


@functools.cache
def code_fingerprint() -> str:
    """SHA-256 (16 hex digits) of the source files of :data:`SOURCES`."""
    root = Path(__file__).resolve().parents[2]
    digest = hashlib.sha256()
    for name in SOURCES:
        path = root / name
        for f in sorted(path.rglob("*.py")) if path.is_dir() else [path]:
            digest.update(f.relative_to(root).as_posix().encode())
            digest.update(f.read_bytes())
    return digest.hexdigest()[:16]


def table_key(scene: Scene, level: int, version: int, grid: tuple[int, int]) -> str:
    """The table's key (JSON): everything its values depend on, the code included."""
    return json.dumps(
        {
            "section": section_key(scene),
            "v_range": v_range(scene),
            "p_range": p_range(scene, level),
            "grid": list(grid),
            "version": version,
            "code": code_fingerprint(),
        },
        sort_keys=True,
    )


def record_key(kind: str, scene: Scene, **extra: Any) -> str:
    """The key (JSON) of a small :func:`cached_json` record of ``scene``'s section: what it
    is (``kind``), the section, ``extra`` (its other inputs) and the solver's source."""
    return json.dumps({kind: section_key(scene), **extra, "code": code_fingerprint()}, sort_keys=True)


def table_file(directory: Path, key: str) -> Path:
    return directory / f"{hashlib.sha256(key.encode()).hexdigest()[:32]}.npz"


@contextlib.contextmanager
def _locked(path: Path) -> Iterator[None]:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def cached_table(key: str, build: Callable[[], SectionTable]) -> tuple[SectionTable, bool]:
    """The table of ``key`` from the cache, or built by ``build()`` and stored.

    Returns the table and whether it was built here. With the cache off, always builds.
    A cache that cannot be written (read-only, full) is skipped with a warning.
    """
    from orchestrator.models.slice import SectionTable

    directory = cache_dir()
    if directory is None:
        return build(), True
    path = table_file(directory, key)
    table = SectionTable.load(path, key)
    if table is not None:
        return table, False
    try:
        with _locked(path.with_suffix(".lock")):
            table = SectionTable.load(path, key)  # built by another worker while we waited
            if table is not None:
                return table, False
            table = build()
            table.save(path, key)
            return table, True
    except OSError as exc:
        log.warning("section table cache %s not usable (%s): building without it", directory, exc)
        return build(), True


def cached_json(key: str, compute: Callable[[], dict[str, Any]]) -> dict[str, Any]:
    """A small record (JSON values) of ``key`` from the cache, or computed and stored;
    floats round-trip exactly through JSON (repr), so a cached record equals a computed one."""
    directory = cache_dir()
    if directory is None:
        return compute()
    path = table_file(directory, key).with_suffix(".json")
    try:
        stored = json.loads(path.read_text())
        if stored.get("key") == key:
            return dict(stored["values"])
    except (OSError, ValueError, KeyError):
        pass
    values = compute()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps({"key": key, "values": values}))
        os.replace(tmp, path)
    except OSError as exc:
        log.warning("section table cache %s not usable (%s)", directory, exc)
    return values
