"""The shared section-table cache: quantised ranges, keys, reuse identical to a rebuild,
concurrent workers, growth to the next level.

The runs use the slice model on the draft mesh with trilinear sections, 12 steps per cycle
over one cycle (a table in about 3 s, a run from a cached table in well under 1 s).
"""

import functools
import json
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from fast_settings import FAST_SLICE as FAST

from orchestrator.models import section_cache
from orchestrator.models import slice as slice_model
from orchestrator.models.section_cache import (
    CACHE_ENV,
    cached_table,
    p_level,
    p_range,
    table_file,
    table_key,
    v_range,
)
from orchestrator.models.slice import SectionTable, run_slice
from orchestrator.outputs.history import read_history
from orchestrator.outputs.layout import HISTORY_FILE
from orchestrator.problem.scene import load_scene


def scene(*extra):
    return load_scene("cases/default.toml", FAST + list(extra))


def history(out):
    h = read_history(Path(out) / HISTORY_FILE)
    return {k: v for k, v in h.items() if k != "wall_time_s"}


# ---------------------------------------------------------------------- ranges and keys
@pytest.mark.parametrize("ratio", [-0.0025, -0.005, -0.0075, -0.01, -0.0125, -0.015, -0.04])
def test_the_v_range_is_the_next_power_of_two_step_above_the_amplitude(ratio):
    s = scene(f"loading.amplitude_ratio={ratio}")
    v = v_range(s)
    assert v < 0 and 1.0 <= v / s.amplitude < 2.0
    k = np.log2(abs(v) / s.geometry.cell_height * 1024)
    assert k == pytest.approx(round(k), abs=1e-12)


def test_the_p_level_is_the_smallest_power_of_four_range_that_covers_the_need():
    s = scene()
    for need in (1.0, 9.99e3, 1e4, 1.0001e4, 3e6, 4.2e7):
        n = p_level(s, need)
        assert p_range(s, n) >= need * (1 - 1e-12)
        assert n == 0 or p_range(s, n - 1) < need


def test_the_key_holds_what_the_section_depends_on_and_not_the_flow():
    base = table_key(scene(), 5, 6, (9, 7))
    assert table_key(scene("fluid.mu=20", "loading.omega=100"), 5, 6, (9, 7)) == base
    assert table_key(scene("loading.amplitude_ratio=-0.015"), 5, 6, (9, 7)) == base  # one v range
    changes = (
        ("numerics.tube_element=hex2", "numerics.matrix_element=hex2"),
        ("numerics.mesh=coarse",),
        ("matrix.G=11e6",),
        ("loading.amplitude_ratio=-0.005",),
    )
    for change in changes:
        assert table_key(scene(*change), 5, 6, (9, 7)) != base, change
    assert table_key(scene(), 6, 6, (9, 7)) != base and table_key(scene(), 5, 7, (9, 7)) != base
    assert json.loads(base)["code"] == section_cache.code_fingerprint()


# ---------------------------------------------------------------------- reuse
def test_a_run_from_the_cache_repeats_a_fresh_build_exactly(tmp_path, monkeypatch):
    """The first run builds the table; a run at another viscosity (the same level) and a
    rerun read it from the cache; with the cache off the rerun builds its own. The reruns'
    histories are bitwise equal to the first run's."""
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "cache"))
    first = run_slice(scene(), tmp_path / "a", progress=False)
    other = run_slice(scene("fluid.mu=5.5"), tmp_path / "b", progress=False)
    again = run_slice(scene(), tmp_path / "c", progress=False)
    monkeypatch.setenv(CACHE_ENV, "off")
    rebuilt = run_slice(scene(), tmp_path / "d", progress=False)
    assert len(list((tmp_path / "cache").glob("*.npz"))) == 1
    built = first.summary["time_split_s"]["solid"]
    assert rebuilt.summary["time_split_s"]["solid"] > 0.5 * built
    assert other.summary["time_split_s"]["solid"] < 0.05 * built
    assert again.summary["time_split_s"]["solid"] < 0.05 * built
    for out in ("c", "d"):
        for key, column in history(tmp_path / "a").items():
            np.testing.assert_array_equal(history(tmp_path / out)[key], column, err_msg=f"{out} {key}")


def test_a_stale_or_broken_cache_file_is_rebuilt(tmp_path, monkeypatch):
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "cache"))
    s = scene()
    run_slice(s, tmp_path / "a", progress=False)
    (path,) = (tmp_path / "cache").glob("*.npz")
    path.write_bytes(b"not a table")
    again = run_slice(s, tmp_path / "b", progress=False)
    assert again.summary["time_split_s"]["solid"] > 0.3 * again.summary["wall_time_s"]  # it built
    with np.load(path) as stored:  # and the cache holds a good table again
        assert SectionTable.load(path, str(stored["key"])) is not None


def _slow_table(counter: str, key: str) -> SectionTable:
    """A stand-in build: half a second, counted in a file."""
    with open(counter, "a") as fh:
        fh.write("built\n")
    time.sleep(0.5)
    v, p = np.linspace(-1.0, 0.0, 4), np.linspace(-1.0, 1.0, 5)
    values = {name: np.outer(v, p) + i for i, name in enumerate(slice_model.FIELDS)}
    values |= {f"d_{name}": np.zeros((4, 5)) for name in slice_model.AXIAL_FIELDS}
    return SectionTable(v, p, values, np.zeros((4, 5), bool))


def _fetch(cache: str, counter: str, key: str) -> bytes:
    import os

    os.environ[CACHE_ENV] = cache
    table, _ = cached_table(key, functools.partial(_slow_table, counter, key))
    return table.values["area"].tobytes()


def test_concurrent_workers_build_a_table_once_and_all_read_it(tmp_path):
    """Four processes ask for one missing table at once: one builds (under the lock), the
    others wait and read it; no partial or temporary file is left."""
    cache, counter, key = str(tmp_path / "cache"), str(tmp_path / "count"), '{"test": 1}'
    with ProcessPoolExecutor(4, mp_context=multiprocessing.get_context("spawn")) as pool:
        got = list(pool.map(_fetch, [cache] * 4, [counter] * 4, [key] * 4))
    assert Path(counter).read_text() == "built\n"
    assert len(set(got)) == 1
    table = table_file(Path(cache), key)
    files = sorted(p.name for p in (tmp_path / "cache").iterdir())
    assert files == sorted([table.name, table.with_suffix(".lock").name])


def test_a_run_that_leaves_its_table_moves_to_the_next_level_which_the_cache_keeps(tmp_path, monkeypatch):
    """With the estimated peak pressure 100 times too small the run starts three or four
    levels low (4^3 = 64 < 100 < 256) and grows level by level to the one a correct
    estimate picks; Sigma within 1e-6 of the correctly started run (their tables differ only
    in range: measured 4e-9 for 6.4 x)."""
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "cache"))
    right = run_slice(scene(), tmp_path / "right", progress=False).summary["efficiency"]
    estimate = slice_model.estimate_peak_pressure
    monkeypatch.setattr(slice_model, "estimate_peak_pressure", lambda *a: estimate(*a) / 100)
    low = run_slice(scene(), tmp_path / "low", progress=False).summary["efficiency"]
    assert len(list((tmp_path / "cache").glob("*.npz"))) >= 3
    assert low == pytest.approx(right, rel=1e-6)


@pytest.mark.parametrize(
    "ratio, omega_mu_over_pi", [(-0.0025, 10), (-0.0025, 200), (-0.015, 10), (-0.015, 200)]
)
def test_the_pressure_estimate_bounds_the_peak_so_no_run_enlarges_its_first_table(
    tmp_path, monkeypatch, ratio, omega_mu_over_pi
):
    """The table's range starts at the estimate itself (PRESSURE_MARGIN = 1), which holds
    because the estimate is a bound: at the corners of the efficiency map the run's peak
    |p| stays below it and no run leaves its first table."""
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "cache"))
    s = scene(f"loading.amplitude_ratio={ratio}", f"fluid.mu={omega_mu_over_pi / 20}")  # omega = 20 pi
    run = slice_model.SliceRun(s, tmp_path / "run")
    estimate = slice_model.estimate_peak_pressure(s, lambda: run.section, s.amplitude)
    result = run.run(progress=False, plot=False)
    assert result.summary["status"] == "finished"
    assert result.summary["slice"]["table_enlargements"] == 0
    assert np.abs(read_history(result.history_path)["p_center"]).max() <= estimate


def test_a_sweep_hands_its_workers_one_point_per_table_first(tmp_path, monkeypatch):
    """Each table is built by the first point that needs it: a sweep submits one point per
    distinct first table before the rest (in sweep order), so that its workers build
    different tables at once instead of waiting for one another's; each as soon as its key
    is known, before the later points' keys are looked up. With the cache off (no table is
    shared) the order stays the sweep's."""
    from orchestrator.workflows.sweep import _tables_first, load_sweep

    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "cache"))
    toml_value = {True: str, False: json.dumps}  # numbers as they are, names quoted
    settings = "\n".join(f'"{k}" = {toml_value[v[0].isdigit()](v)}' for k, v in (e.split("=") for e in FAST))
    path = tmp_path / "s.toml"
    path.write_text(
        f'base = "{Path("cases/default.toml").resolve()}"\n[set]\n{settings}\n'
        '[grid.product]\n"loading.amplitude_ratio" = [-0.0025, -0.015]\n"fluid.mu" = [0.5, 5.0, 20.0]\n'
    )
    points = load_sweep(path, check=False).points
    tasks = [(p, str(tmp_path / p.id), False) for p in points]
    key = {p.id: slice_model.first_table_key(p.scene) for p in points}
    distinct = list(dict.fromkeys(key.values()))
    assert len(distinct) >= 4  # two v ranges, two or more pressure levels each
    looked_up = []
    monkeypatch.setattr(slice_model, "first_table_key", lambda s: looked_up.append(s) or key_of[id(s)])
    key_of = {id(p.scene): key[p.id] for p in points}
    order = _tables_first(tasks)
    assert next(order)[0].id == points[0].id and len(looked_up) == 1  # submitted at once
    ordered = [points[0].id] + [p.id for p, _, _ in order]
    lead = ordered[: len(distinct)]
    assert [key[i] for i in lead] == distinct
    assert ordered[len(distinct) :] == [p.id for p in points if p.id not in lead]
    monkeypatch.setenv(CACHE_ENV, "off")
    assert [p.id for p, _, _ in _tables_first(tasks)] == [p.id for p in points]
