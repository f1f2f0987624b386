"""One place that decides whether the OpenFOAM tests can run.

A test marked ``openfoam`` runs a binary of OpenFOAM v1912 (pimpleFoam, checkMesh,
blockMesh). Where the solver is not on PATH every such test is skipped with the reason,
instead of failing deep inside a subprocess call; pure-Python tests carry no marker.
"""

import os
import shutil
import tempfile

import pytest

from foam_case import layout

#: The OpenFOAM binaries the tests run (the solver and two utilities).
BINARIES = (layout.SOLVER, "checkMesh", "blockMesh")


def pytest_configure(config):
    """Slice runs share section tables through a cache (orchestrator.models.section_cache):
    the tests get one of their own, never the user's (a test that tests the cache sets
    its own)."""
    from orchestrator.models.section_cache import CACHE_ENV

    path = tempfile.mkdtemp(prefix="macfsi-test-tables-")
    os.environ[CACHE_ENV] = path
    config.add_cleanup(lambda: shutil.rmtree(path, ignore_errors=True))


def openfoam_missing() -> str | None:
    """Why the OpenFOAM tests cannot run here, or None when they can."""
    missing = [name for name in BINARIES if shutil.which(name) is None]
    if missing:
        return f"OpenFOAM v1912 not available: {', '.join(missing)} not on PATH"
    return None


def pytest_collection_modifyitems(config, items):
    reason = openfoam_missing()
    if reason is None:
        return
    skip = pytest.mark.skip(reason=reason)
    for item in items:
        if "openfoam" in item.keywords:
            item.add_marker(skip)
