"""Solid benchmark: the old trilinear kernel and the scikit-fem one side by side, per Newton iteration.

One process holds both implementations: the ``solid`` package of the current tree (new,
scikit-fem elements ``hex1``, ``hexs2``, ``hex2``) and the ``solid`` package of commit
``--old`` (default 6f1725b, the own trilinear kernel), extracted with ``git archive``
into a temporary directory and imported as ``solid_old``. For the default scene's cell
on each level it builds old ``hex1`` and new ``hex1`` / ``hexs2`` / ``hex2`` models with
the scene's materials and the cell's fixed dofs (as ``orchestrator.models.solid_cell``:
the old one from the mesh's node sets, the new one from ``model.face_nodes``), and
times, interleaved (every repeat runs every implementation once, in a rotated order, so
that load from another process on the machine hits all of them alike):

- ``kernel_tangent_s``: ``model.kernel(u, tangent=True)`` (internal force and element tangents);
- ``kernel_residual_s``: ``model.kernel(u, tangent=False)``;
- ``scatter_s``: element tangents into the fixed CSR pattern of ``K_ff`` and ``K_fD``;
- ``factorization_s``: numerical factorization of ``K_ff`` (PARDISO, symbolic analysis
  reused, as in every Newton iteration after the first; ``analysis_s`` is the first call,
  analysis included);
- ``solve_s``: forward/back substitution for the Newton correction;
- ``newton_iteration_s``: one full-Newton iteration as ``solid.solvers`` does it, timed as
  one block: the engine's assembly (kernel with tangent + scatter) + factorization + solve
  (the line-search trial's tangent assembly is the next iteration's assembly).

The displacement ``u`` is the same smooth field for every implementation, evaluated at the
model's nodes: 1 % compression in y with lateral bulging and a bending mode (nonzero F - I,
pressure and geometric terms everywhere). Reported times are the minimum over
``--repeat`` repeats (the median is in the result files). Old and new ``hex1`` are
checked against each other: relative differences of the internal force vector and of
the assembled ``K_ff`` (same dofs, same fixed set).

Prints a table and writes bench/results/solid.{csv,json} (rows keyed by level and
implementation; rows of other levels from earlier runs are kept in the JSON).

    python3 bench/solid.py [--levels coarse medium] [--elements hex1 hexs2 hex2 hexs2/hex2] [--repeat 5] [--old 6f1725b]

An ``--elements`` entry ``TUBE/MATRIX`` (e.g. ``hexs2/hex2``) mixes two quadratic families.
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import element_overrides, merge_json, print_table, write_csv

ROOT = Path(__file__).resolve().parents[1]
RESULTS = Path(__file__).resolve().parent / "results"
SCENE = ROOT / "cases" / "default.toml"
# This file's name would shadow the `solid` package: drop bench/ from the import path, and
# put this tree first (an editable install may point at another checkout).
sys.path[:] = [str(ROOT)] + [
    p for p in sys.path if Path(p or ".").resolve() != Path(__file__).parent.resolve()
]

import numpy as np  # noqa: E402

#: The reference: the last commit with the own trilinear kernel.
OLD_COMMIT = "6f1725b"
STRAIN = 0.01  #: compression of the displacement field (fraction of the cell height)
TIMES = [
    "kernel_tangent_s",
    "kernel_residual_s",
    "scatter_s",
    "factorization_s",
    "solve_s",
    "newton_iteration_s",
]


def import_old(commit: str, tmp: Path):
    """The ``solid`` package of ``commit`` imported as ``solid_old`` (coexists with ``solid``)."""
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", commit, "solid"], check=True, capture_output=True
    )
    subprocess.run(["tar", "-x", "-C", str(tmp)], input=archive.stdout, check=True)
    pkg = tmp / "solid"
    spec = importlib.util.spec_from_file_location(
        "solid_old", pkg / "__init__.py", submodule_search_locations=[str(pkg)]
    )
    mod = importlib.util.module_from_spec(spec)
    sys.modules["solid_old"] = mod  # before exec: its relative imports resolve to solid_old.*
    spec.loader.exec_module(mod)
    return mod


def displacement(points: np.ndarray, strain: float = STRAIN) -> np.ndarray:
    """A smooth field (N, 3), m: ``strain`` compression in y, lateral bulge in x, a bending mode."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    L = hi - lo
    s = (points - lo) / L
    u = np.empty_like(points)
    u[:, 0] = 0.4 * strain * L[0] * s[:, 0] * (1 + 0.5 * np.sin(np.pi * s[:, 2]))
    u[:, 1] = -strain * L[1] * s[:, 1] + 0.2 * strain * L[1] * np.sin(np.pi * s[:, 0]) * np.sin(
        np.pi * s[:, 2]
    )
    u[:, 2] = 0.1 * strain * L[2] * s[:, 2] * s[:, 1]
    return u


class Case:
    """One implementation on one mesh: model, fixed dofs, solver engine, displacement."""

    def __init__(self, name: str, pkg, mesh, mats, element: str | list[str] | None) -> None:
        from orchestrator.models.solid_cell import ZERO_DISPLACEMENT

        self.name = name
        t0 = time.perf_counter()
        if element is None:  # old: nodes = mesh vertices, fixed dofs from the mesh's node sets
            self.model = pkg.SolidModel(mesh.points, mesh.hexes, mesh.region, mats)
            nodes = mesh.nodes
        else:
            self.model = pkg.SolidModel(mesh.points, mesh.hexes, mesh.region, mats, element=element)

            def nodes(name: str) -> np.ndarray:
                return self.model.face_nodes(mesh.facets[name])

        pairs = list(ZERO_DISPLACEMENT) + [("top", 1)]
        self.fixed = np.unique(np.concatenate([pkg.node_dofs(nodes(n), [c]) for n, c in pairs]))
        self.solver = pkg.StaticSolver(self.model, self.fixed, pkg.NewtonOptions(modified=False))
        self.engine = self.solver.engine
        self.setup_s = time.perf_counter() - t0
        self.u = displacement(self.model.points).ravel()
        self.times: dict[str, list[float]] = {k: [] for k in TIMES}
        self.analysis_s = float("nan")

    def run(self, record: bool = True) -> None:
        """One round of every measurement (``record=False``: warm-up, analysis included)."""
        m, eng, u = self.model, self.engine, self.u
        pat, lin, free = eng.pattern, eng.lin, eng.free
        t = {}
        t0 = time.perf_counter()
        Ke = m.kernel(u, tangent=True).Ke
        t["kernel_tangent_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        res = m.kernel(u, tangent=False)
        t["kernel_residual_s"] = time.perf_counter() - t0
        assert res.valid, f"{self.name}: inverted elements at the benchmark displacement"
        t0 = time.perf_counter()
        ff, fd = pat.element_scatter(Ke)
        A = pat.ff.matrix(ff)
        pat.fd.matrix(fd)
        t["scatter_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        lin.factorize(A)
        t["factorization_s"] = time.perf_counter() - t0
        if not record:
            self.analysis_s = t["factorization_s"]
        rhs = -res.f_int[free]
        t0 = time.perf_counter()
        lin.solve(rhs)
        t["solve_s"] = time.perf_counter() - t0
        # one full-Newton iteration, as solid.solvers._Engine does it (no loads, no prescribed increment)
        si = sys.modules[eng.__module__].SolveInfo()
        t0 = time.perf_counter()
        r, ff, fd, valid, _ = eng.assemble(u, [], True, si)
        lin.factorize(pat.ff.matrix(ff))
        du = np.zeros_like(u)
        du[free] = lin.solve(-r[free])
        t["newton_iteration_s"] = time.perf_counter() - t0
        self.du_norm = float(np.linalg.norm(du))
        if record:
            for k, v in t.items():
                self.times[k].append(v)

    def row(self, level: str, repeat: int) -> dict:
        m, pat = self.model, self.engine.pattern
        out = {
            "level": level,
            "implementation": self.name,
            "hexes": m.n_elements,
            "nodes": m.n_nodes,
            "ndof": m.ndof,
            "free_dofs": pat.nf,
            "nnz_Kff": pat.ff.nnz,
            "solver": self.engine.lin.backend,
            "repeat": repeat,
            "setup_s": self.setup_s,
            "analysis_s": self.analysis_s,
        }
        for k in TIMES:
            out[k] = min(self.times[k])
        for k in TIMES:
            out[k.replace("_s", "_median_s")] = statistics.median(self.times[k])
        return out

    def release(self) -> None:
        self.engine.lin.release()
        self.model._Ke = None


def hex1_check(old: Case, new: Case) -> dict:
    """Relative differences of old and new hex1: internal force and assembled K_ff."""
    if old.model.ndof != new.model.ndof or not np.allclose(old.model.points, new.model.points):
        return {"f_int_rel_diff": float("nan"), "K_ff_rel_diff": float("nan"), "same_fixed_dofs": False}
    ro = old.model.kernel(old.u, tangent=True)
    fo = ro.f_int.copy()
    Ko = old.engine.pattern.ff.matrix(old.engine.pattern.element_scatter(ro.Ke)[0])
    rn = new.model.kernel(new.u, tangent=True)
    Kn = new.engine.pattern.ff.matrix(new.engine.pattern.element_scatter(rn.Ke)[0])
    same_fixed = np.array_equal(np.sort(old.fixed), np.sort(new.fixed))
    dK = float(np.linalg.norm((Kn - Ko).data) / np.linalg.norm(Ko.data)) if same_fixed else float("nan")
    return {
        "f_int_rel_diff": float(np.linalg.norm(rn.f_int - fo) / np.linalg.norm(fo)),
        "K_ff_rel_diff": dK,
        "same_fixed_dofs": bool(same_fixed),
    }


def measure(level: str, families: list[str], repeat: int, solid_old) -> tuple[list[dict], dict]:
    import solid
    from orchestrator.models.solid_cell import elements, materials
    from orchestrator.problem.mesh import build_meshes
    from orchestrator.problem.scene import load_scene

    scene = load_scene(SCENE, [f"numerics.mesh={level}"])
    mesh = build_meshes(scene.geometry, level).solid
    mats_old = [
        solid_old.NeoHookean(G=m.G, nu=m.nu, rho=m.rho)
        if isinstance(m, solid.NeoHookean)
        else solid_old.SaintVenantKirchhoff(E=m.E, nu=m.nu, rho=m.rho)
        for m in materials(scene)
    ]
    cases = [Case("old hex1", solid_old, mesh, mats_old, None)]
    cases += [
        Case(f"new {e}", solid, mesh, materials(scene), elements(load_scene(SCENE, element_overrides(e))))
        for e in families
    ]
    for c in cases:
        c.run(record=False)
    for k in range(repeat):
        n = k % len(cases)
        for c in cases[n:] + cases[:n]:
            c.run()
        print(f"  {level}: repeat {k + 1}/{repeat} done", file=sys.stderr, flush=True)
    check = {}
    new1 = next((c for c in cases if c.name == "new hex1"), None)
    if new1 is not None:
        check = hex1_check(cases[0], new1)
    rows = [c.row(level, repeat) for c in cases]
    for c in cases:
        c.release()
    base = rows[0]
    for r in rows:
        for k in ("kernel_tangent_s", "kernel_residual_s", "newton_iteration_s"):
            r[k.replace("_s", "_vs_old")] = r[k] / base[k]
        r.update({k: v for k, v in check.items() if r["implementation"] in ("old hex1", "new hex1")})
    return rows, check


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--levels", nargs="+", default=["coarse", "medium"])
    p.add_argument("--elements", nargs="+", default=["hex1", "hexs2", "hex2"], help="new element families")
    p.add_argument("--repeat", type=int, default=5, help="timed repeats (minimum reported)")
    p.add_argument("--old", default=OLD_COMMIT, help="commit of the old solid package")
    a = p.parse_args()
    t_run = time.perf_counter()
    rows, checks = [], {}
    with tempfile.TemporaryDirectory(prefix="solid_old_") as tmp:
        solid_old = import_old(a.old, Path(tmp))
        for level in a.levels:
            r, checks[level] = measure(level, a.elements, a.repeat, solid_old)
            rows += r
    cols = [
        "level",
        "implementation",
        "ndof",
        "nnz_Kff",
        *TIMES,
        "kernel_tangent_vs_old",
        "newton_iteration_vs_old",
    ]
    print(f"old = solid of {a.old}; times in s, minimum of {a.repeat} interleaved repeats")
    print_table(rows, cols, right=True)
    for level, c in checks.items():
        if c:
            print(
                f"{level}: old vs new hex1: |f_new - f_old| / |f_old| = {c['f_int_rel_diff']:.3g}, "
                f"|K_new - K_old| / |K_old| = {c['K_ff_rel_diff']:.3g} (same fixed dofs: {c['same_fixed_dofs']})"
            )
    for r in rows:
        if r["implementation"] == "new hex1":
            ok = r["newton_iteration_vs_old"] <= 1.5
            print(
                f"{r['level']}: new hex1 Newton iteration = {r['newton_iteration_vs_old']:.2f} x old "
                f"(target <= 1.5: {'met' if ok else 'NOT met'})"
            )
    print(f"total run time {time.perf_counter() - t_run:.1f} s")
    RESULTS.mkdir(exist_ok=True)
    write_csv(RESULTS / "solid.csv", rows)
    merge_json(RESULTS / "solid.json", rows, key=lambda r: (r.get("level"), r.get("implementation")))


if __name__ == "__main__":
    main()
