"""The speed-accuracy trade: model x mesh level x steps per cycle x coupling tolerance.

For each scene (the default point, omega*mu = 90 pi Pa, and 10 pi and 200 pi Pa at the
same A/H) every option of the plan runs as ``macfsi run`` would (``orchestrator.workflows.simulate.run_scene``,
each in its own process, ``--budget`` seconds at most) into
``bench/results/tradeoff/<scene>/<label>/``. Each option's Sigma and max centre pressure
are compared with the scene's *reference*: the extrapolated 3D value of a ``macfsi
converge`` mesh study (:data:`REFERENCE_LEVELS` at :data:`REFERENCE_STEPS` steps per
cycle), run into ``bench/results/tradeoff/<scene>/converge/`` (or read from an existing
ladder directory, ``--reference SCENE=DIR``); its two 3D points are also the options
``3d-coarse-s36`` and ``3d-medium-s36``. Until a scene's ladder has finished, its
reference is the finest finished 3D run (``reference_kind`` says which). Reported per
option: the signed errors ``value / reference - 1``, the reference's own relative
uncertainty (its GCI band: a smaller error is not resolved), the wall time and the
speed-up over the reference ladder's finest point. A CSV and JSON
(``bench/results/tradeoff.{csv,json}``) and a Pareto plot (|error| against wall time,
``bench/results/tradeoff.png``) are written; ``--write-table`` also writes the package's
table of expected errors (``orchestrator/problem/model_errors.json``, read by
``orchestrator.problem.accuracy``; every run's summary.json quotes its row) from the
scenes whose reference is extrapolated.

Wall time of a run = the sum of its per-step wall times (``history.csv``, so a run resumed
after ``--budget`` stopped it counts every step once) plus, for the slice model, the
section-table build. A run directory whose run finished for the same resolved scene is
reused (``--fresh`` reruns everything); an unfinished one resumes. The machine is shared
and noisy: compare times measured in one invocation, and read the ``load`` column (the
1-minute load average when the run ended).

    python3 bench/tradeoff.py [--plan quick|full] [--scenes default small large]
                              [--reference SCENE=DIR ...] [--budget 14400] [--fresh]
                              [--write-table]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import time
import tomllib
from pathlib import Path

from _common import run_budgeted, write_atomic, write_csv

RESULTS = Path(__file__).parent / "results"
ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "cases" / "default.toml"
# bench/solid.py would shadow the `solid` package: drop bench/ from the import path.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).parent.resolve()]
os.environ.setdefault("WM_PROJECT_DIR", "/usr/share/openfoam")

#: The scenes: the reference point (omega*mu = 90 pi Pa) and omega*mu = 10 pi and 200 pi Pa.
SCENES = {"default": [], "small": ["fluid.mu=0.5"], "large": ["fluid.mu=10.0"]}
#: The reference ladder of each scene: a 3D mesh study (``macfsi converge``).
REFERENCE_LEVELS = ("coarse", "medium")
REFERENCE_STEPS = 36
#: The coupling tolerance the ladder runs at (the scene's, cases/default.toml).
REFERENCE_TOLERANCE = 1e-4
TABLE = ROOT / "orchestrator" / "problem" / "model_errors.json"
LEVELS = ("draft", "coarse", "medium", "fine")
#: A run directory whose history changed this recently (s) belongs to a running process.
BUSY_S = 900.0
#: (model, mesh, steps per cycle, coupling tolerance); the slice model has no coupling.
SLICES = [("slice", m, s, None) for m in LEVELS for s in (18, 36, 72)]
PLANS = {
    "quick": {
        scene: [
            ("3d", "draft", 36, 1e-4),
            ("3d", "coarse", 36, 1e-4),
            ("slice", "draft", 36, None),
            ("slice", "coarse", 36, None),
            ("slice", "medium", 36, None),
        ]
        for scene in SCENES
    },
    "full": {
        scene: [
            ("3d", "draft", 36, 1e-4),
            ("3d", "coarse", 18, 1e-4),
            ("3d", "coarse", 36, 1e-4),
            ("3d", "coarse", 72, 1e-4),
            *([("3d", "coarse", 36, 1e-3), ("3d", "coarse", 36, 2.5e-5)] if scene == "default" else []),
            ("3d", "medium", 36, 1e-4),
            *SLICES,
        ]
        for scene in SCENES
    },
}
COLUMNS = (
    "scene",
    "label",
    "model",
    "mesh",
    "steps",
    "tolerance",
    "status",
    "sigma",
    "sigma_error",
    "p_center_max",
    "p_center_error",
    "reference_u",
    "wall_s",
    "speedup",
    "load",
    "reference",
    "reference_kind",
    "reused",
)


def label(model: str, mesh: str, steps: int, tol: float | None) -> str:
    tol_text = "" if tol is None else "-tol" + f"{tol:.1e}".replace(".0e", "e")
    return f"{model}-{mesh}-s{steps}{tol_text}"


def overrides(scene: str, model: str, mesh: str, steps: int, tol: float | None) -> list[str]:
    o = SCENES[scene] + [
        f"numerics.fidelity={model}",
        f"numerics.mesh={mesh}",
        f"numerics.steps_per_cycle={steps}",
        "numerics.vtu_interval=0",
    ]
    return o + ([f"coupling.tolerance={tol!r}"] if tol is not None else [])


def _comparable(data: dict, keys: dict) -> dict:
    """A resolved scene without what does not change its answers (its name, VTU output)
    and restricted to the keys of ``keys`` (a run written before a key existed ran with
    that key's behaviour of its time; the key is not compared)."""
    data = json.loads(json.dumps(data))
    data.pop("name", None)
    data.get("numerics", {}).pop("vtu_interval", None)
    return {s: {k: v for k, v in d.items() if k in keys.get(s, {})} for s, d in data.items() if s in keys}


def _finished(out: Path, scene) -> bool:
    """The run in ``out`` finished for this resolved scene."""
    from orchestrator.problem.scene import scene_to_dict

    try:
        summary = json.loads((out / "summary.json").read_text())
        written = tomllib.loads((out / "scene.toml").read_text())
    except (OSError, ValueError):
        return False
    now = scene_to_dict(scene)
    return summary.get("status") == "finished" and _comparable(written, now) == _comparable(now, written)


def ladder_point(ladder: Path, cfg: tuple) -> Path | None:
    """The reference ladder's run directory of option ``cfg``, if the ladder has that point."""
    model, mesh, steps, tol = cfg
    if model == "3d" and mesh in REFERENCE_LEVELS and steps == REFERENCE_STEPS and tol == REFERENCE_TOLERANCE:
        return ladder / "points" / f"{mesh}-{steps}"
    return None


def run_one(scene_name: str, cfg: tuple, budget: float, fresh: bool, ladder: Path) -> dict:
    from orchestrator.outputs.history import read_history
    from orchestrator.problem.accuracy import option_key
    from orchestrator.problem.scene import load_scene

    model, mesh, steps, tol = cfg
    name = label(*cfg)
    scene = load_scene(SCENE, overrides(scene_name, *cfg))
    in_ladder = ladder_point(ladder, cfg)
    out = in_ladder or RESULTS / "tradeoff" / scene_name / name
    if fresh and out.exists() and in_ladder is None:
        shutil.rmtree(out)
    reused = _finished(out, scene)
    status = "finished" if reused else "running"
    history = out / "history.csv"
    if in_ladder is not None and not reused:
        status, reused = "in reference ladder (not finished)", True
    elif not reused and history.exists() and time.time() - history.stat().st_mtime < BUSY_S:
        print(f"[{scene_name}] {name}: busy (another process is writing it); not touched")
        status, reused = "busy", True
    if not reused:
        resume = (out / "checkpoint" / "state.npz").exists()
        cmd = [
            sys.executable,
            "-m",
            "orchestrator.workflows.cli",
            "run",
            str(SCENE),
            "--out",
            str(out),
            "--quiet",
            *sum((["--set", o] for o in overrides(scene_name, *cfg)), []),
        ]
        if resume:
            cmd.append("--resume")
        print(f"[{scene_name}] {name}: {'resuming' if resume else 'running'}", flush=True)
        code, _, stderr = run_budgeted(cmd, budget, stderr=True, cwd=ROOT)
        status = {0: "finished", None: "timeout"}.get(code, "failed")
        if status == "failed":
            print(stderr[-800:], file=sys.stderr)
    row = {
        "scene": scene_name,
        "label": name,
        "model": model,
        "mesh": mesh,
        "steps": steps,
        "tolerance": tol if tol is not None else "",
        "status": status,
        "reused": reused,
        "load": round(os.getloadavg()[0], 2),
        "dir": str(out),
        "option": option_key(scene),
    }
    try:
        summary = json.loads((out / "summary.json").read_text())
        h = read_history(out / "history.csv")
    except (OSError, ValueError):
        return row | {"sigma": math.nan, "p_center_max": math.nan, "wall_s": math.nan}
    if status not in ("timeout", "in reference ladder (not finished)"):
        status = summary.get("status", status)
    wall = float(sum(w for w in h["wall_time_s"] if math.isfinite(w)))
    if summary.get("model") == "slice":  # the section table is built before the first row
        wall += float(summary.get("slice", {}).get("table_build_time_s", 0.0) or 0.0)
    return row | {
        "status": status,
        "sigma": float(summary.get("efficiency", math.nan)),
        "p_center_max": float(summary.get("max_p_center", math.nan)),
        "wall_s": wall,
    }


# ---------------------------------------------------------------------- references
def _busy(ladder: Path) -> bool:
    """Whether another process is running a point of the ladder (a history written lately)."""
    recent = [time.time() - h.stat().st_mtime < BUSY_S for h in ladder.glob("points/*/history.csv")]
    if any(recent):
        print(f"reference ladder {ladder}: busy (another process is running it); not touched")
    return any(recent)


def run_ladder(scene_name: str, ladder: Path, budget: float) -> None:
    """Run (or resume) the scene's reference ladder with ``macfsi converge``."""
    cmd = [
        sys.executable,
        "-m",
        "orchestrator.workflows.cli",
        "converge",
        str(SCENE),
        "--out",
        str(ladder),
        "--levels",
        ",".join(REFERENCE_LEVELS),
        "--steps",
        str(REFERENCE_STEPS),
        "--fidelity",
        "3d",
        "--quiet",
        *sum((["--set", o] for o in [*SCENES[scene_name], "numerics.vtu_interval=0"]), []),
    ]
    print(f"[{scene_name}] reference ladder {ladder}: running", flush=True)
    code, _, stderr = run_budgeted(cmd, budget, stderr=True, cwd=ROOT)
    if code not in (0, None):
        print(stderr[-800:], file=sys.stderr)


def read_reference(ladder: Path) -> dict | None:
    """The extrapolated Sigma and max centre pressure of a finished reference ladder, with
    their uncertainties (``report.json`` of ``macfsi converge``); None if it is not finished."""
    try:
        report = json.loads((ladder / "report.json").read_text())
    except (OSError, ValueError):
        return None
    if any(p["status"] != "finished" for p in report["points"].values()):
        return None
    ref = {"kind": "extrapolated", "ladder": str(ladder), "shared_point": report["shared_point"]}
    for key, name in (("efficiency", "sigma"), ("max_p_center", "p_center_max")):
        est = report["quantities"][key]["mesh"]
        if est is None:
            return None
        ref[name] = est["extrapolated"]
        ref[f"{name}_u"] = est["uncertainty"]
        ref[f"{name}_status"] = est["status"]
    return ref


def finest_run(rows: list[dict]) -> dict | None:
    """The finished 3D run of the finest mesh, then most steps, then tightest tolerance."""
    done = [r for r in rows if r["model"] == "3d" and r["status"] == "finished" and math.isfinite(r["sigma"])]
    if not done:
        return None
    best = max(done, key=lambda r: (LEVELS.index(r["mesh"]), r["steps"], -float(r["tolerance"])))
    return {
        "kind": "finest run",
        "label": best["label"],
        "sigma": best["sigma"],
        "p_center_max": best["p_center_max"],
        "sigma_u": math.nan,
        "p_center_max_u": math.nan,
    }


def with_time_correction(ref: dict, scene_rows: list[dict]) -> dict:
    """The mesh-extrapolated reference at :data:`REFERENCE_STEPS` moved to the time limit
    too, when the scene's 3D coarse runs at 18, 36 and 72 steps per cycle have finished: the
    time study on coarse (Richardson in dt, the scheme's formal order 2) gives the limit
    ``f_t``; the reference becomes ``f_mesh + (f_t - f_coarse,36)`` with ``U_mesh + U_time``
    (the errors taken as additive, as ``macfsi converge`` combines them)."""
    from orchestrator.problem.richardson import estimate
    from orchestrator.problem.scene import load_scene
    from orchestrator.workflows.converge import TIME_ORDERS

    ladder = {
        r["steps"]: r
        for r in scene_rows
        if r["model"] == "3d"
        and r["mesh"] == "coarse"
        and r["tolerance"] == REFERENCE_TOLERANCE
        and r["status"] == "finished"
    }
    if ref["kind"] != "extrapolated" or not {18, 36, 72} <= set(ladder):
        return ref
    out = dict(ref, kind="extrapolated (mesh and time)")
    for name in ("sigma", "p_center_max"):
        values = [ladder[n][name] for n in (72, 36, 18)]
        e = estimate(values, [1 / 72, 1 / 36, 1 / 18], TIME_ORDERS[load_scene(SCENE).numerics.time_scheme])
        out[name] = ref[name] + (e.extrapolated - ladder[REFERENCE_STEPS][name])
        out[f"{name}_u"] = ref[f"{name}_u"] + e.uncertainty
        out[f"{name}_time_status"] = e.status
    return out


def add_errors(rows: list[dict], references: dict[str, dict | None]) -> None:
    """Each row's signed errors against its scene's reference, the reference's relative
    uncertainty and the speed-up over the reference ladder's finest point."""
    by_scene: dict[str, list[dict]] = {}
    for r in rows:
        by_scene.setdefault(r["scene"], []).append(r)
    for scene, scene_rows in by_scene.items():
        ref = references.get(scene) or finest_run(scene_rows)
        finest = next(
            (r for r in scene_rows if r["mesh"] == REFERENCE_LEVELS[-1] and r["model"] == "3d"), None
        )
        for r in scene_rows:
            r["reference"] = "" if ref is None else ref.get("label", ref.get("ladder", ""))
            r["reference_kind"] = "" if ref is None else ref["kind"]
            ok = ref is not None and math.isfinite(r.get("sigma", math.nan))
            r["sigma_error"] = r["sigma"] / ref["sigma"] - 1 if ok else math.nan
            r["p_center_error"] = r["p_center_max"] / ref["p_center_max"] - 1 if ok else math.nan
            r["reference_u"] = ref["sigma_u"] / abs(ref["sigma"]) if ref is not None else math.nan
            fw = finest["wall_s"] if finest else math.nan
            r["speedup"] = fw / r["wall_s"] if ok and r["wall_s"] > 0 else math.nan


def write_table(rows: list[dict], references: dict[str, dict | None], path: Path) -> dict:
    """The package's table of expected errors (:mod:`orchestrator.problem.accuracy`) from the
    scenes with an extrapolated reference."""
    import subprocess

    from orchestrator.problem.accuracy import cell_keys, omega_mu
    from orchestrator.problem.scene import load_scene

    scenes = {}
    for name, ref in references.items():
        if ref is None or not ref["kind"].startswith("extrapolated"):
            continue
        scene = load_scene(SCENE, SCENES[name])
        scenes[name] = {
            "omega_mu": omega_mu(scene),
            "reference": {
                "kind": ref["kind"],
                "sigma": ref["sigma"],
                "uncertainty": ref["sigma_u"],
                "relative_uncertainty": ref["sigma_u"] / abs(ref["sigma"]),
                "status": ref["sigma_status"],
                "levels": list(REFERENCE_LEVELS),
                "steps": REFERENCE_STEPS,
            },
        }
    options: dict[str, dict] = {}
    for r in rows:
        if r["scene"] not in scenes or r["status"] != "finished" or not math.isfinite(r["sigma_error"]):
            continue
        entry = options.setdefault(
            r["label"], {"label": r["label"], **r["option"], "errors": {}, "wall_s": {}}
        )
        entry["errors"][r["scene"]] = r["sigma_error"]
        entry["wall_s"][r["scene"]] = r["wall_s"]
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=ROOT)
    table = {
        "source": f"python3 bench/tradeoff.py --write-table at {commit.stdout.strip() or '?'}, "
        f"{time.strftime('%Y-%m-%d')}",
        "note": "errors: Sigma / Sigma_ref - 1 against each scene's extrapolated 3D value "
        f"(a mesh study on {', '.join(REFERENCE_LEVELS)} at {REFERENCE_STEPS} steps per cycle; "
        "moved to the time limit by a time study on coarse where its runs finished)",
        "cell": cell_keys(load_scene(SCENE)),
        "scenes": scenes,
        "options": list(options.values()),
    }
    write_atomic(path, json.dumps(table, indent=1) + "\n")
    return table


def pareto(points: list[tuple[float, float]]) -> list[int]:
    """Indices of the non-dominated (time, error) points, sorted by time."""
    order = sorted(range(len(points)), key=lambda i: points[i])
    front, best = [], math.inf
    for i in order:
        if points[i][1] < best:
            front.append(i)
            best = points[i][1]
    return front


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenes = sorted({r["scene"] for r in rows}, key=list(SCENES).index)
    fig, axes = plt.subplots(1, len(scenes), figsize=(5.2 * len(scenes), 4.4), dpi=120, squeeze=False)
    for ax, scene in zip(axes[0], scenes):
        pts = [r for r in rows if r["scene"] == scene and math.isfinite(r["sigma_error"]) and r["wall_s"] > 0]
        for model, marker in (("3d", "s"), ("slice", "o")):
            sel = [r for r in pts if r["model"] == model]
            ax.scatter(
                [r["wall_s"] for r in sel],
                [max(abs(r["sigma_error"]), 1e-5) for r in sel],
                marker=marker,
                label=model,
                alpha=0.8,
            )
            for r in sel:
                ax.annotate(
                    r["label"].replace(f"{model}-", ""),
                    (r["wall_s"], max(abs(r["sigma_error"]), 1e-5)),
                    fontsize=6,
                    xytext=(3, 3),
                    textcoords="offset points",
                )
        front = [pts[i] for i in pareto([(r["wall_s"], abs(r["sigma_error"])) for r in pts])]
        ax.plot(
            [r["wall_s"] for r in front],
            [max(abs(r["sigma_error"]), 1e-5) for r in front],
            "k--",
            lw=0.8,
            label="Pareto front",
        )
        u = next((r["reference_u"] for r in pts if math.isfinite(r["reference_u"])), math.nan)
        if math.isfinite(u):  # errors below the reference's own band are not resolved
            ax.axhspan(1e-5, u, color="0.85", zorder=0, label=f"reference +- {u:.1%}")
        ax.set_xscale("log")
        ax.set_yscale("log")
        kind = next((r["reference_kind"] for r in pts), "")
        ax.set_title(f"{scene}: against the {kind} 3D value", fontsize=9)
        ax.set_xlabel("wall time (s)")
        ax.set_ylabel("|Sigma / Sigma_ref - 1|")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _fmt(v) -> str:
    if isinstance(v, float):
        return "-" if not math.isfinite(v) else f"{v:.4g}"
    return str(v)


def _reference_dirs(pairs: list[str]) -> dict[str, Path]:
    dirs = {name: RESULTS / "tradeoff" / name / "converge" for name in SCENES}
    for text in pairs:
        name, sep, path = text.partition("=")
        if not sep or name not in SCENES:
            raise SystemExit(f"--reference {text}: give SCENE=DIR with SCENE one of {', '.join(SCENES)}")
        dirs[name] = Path(path)
    return dirs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plan", choices=sorted(PLANS), default="full")
    ap.add_argument("--scenes", nargs="+", choices=list(SCENES), default=list(SCENES))
    ap.add_argument(
        "--reference",
        action="append",
        default=[],
        metavar="SCENE=DIR",
        help="a finished (or resumable) reference ladder of SCENE instead of the default "
        "bench/results/tradeoff/SCENE/converge",
    )
    ap.add_argument("--budget", type=float, default=14400.0, help="seconds per run (and per ladder) at most")
    ap.add_argument("--fresh", action="store_true", help="rerun options that already finished")
    ap.add_argument("--write-table", action="store_true", help=f"write {TABLE.relative_to(ROOT)}")
    args = ap.parse_args()
    ladders = _reference_dirs(args.reference)

    if args.plan == "full":  # the reference ladders first: their points are options too
        for name in args.scenes:
            if read_reference(ladders[name]) is None and not _busy(ladders[name]):
                run_ladder(name, ladders[name], args.budget)
    references = {name: read_reference(ladders[name]) for name in args.scenes}
    # then the slice runs: seconds each, and their times are not disturbed by 3D runs
    plan = sorted(
        ((s, cfg) for s in args.scenes for cfg in PLANS[args.plan][s]), key=lambda sc: sc[1][0] != "slice"
    )
    rows = [run_one(s, cfg, args.budget, args.fresh, ladders[s]) for s, cfg in plan]
    rows.sort(key=lambda r: (list(SCENES).index(r["scene"]), r["model"], LEVELS.index(r["mesh"]), r["steps"]))
    references = {
        name: ref and with_time_correction(ref, [r for r in rows if r["scene"] == name])
        for name, ref in references.items()
    }
    add_errors(rows, references)
    RESULTS.mkdir(exist_ok=True)
    write_csv(RESULTS / "tradeoff.csv", rows, list(COLUMNS))
    write_atomic(
        RESULTS / "tradeoff.json",
        json.dumps({"references": references, "rows": rows}, indent=1, default=str) + "\n",
    )
    plot(rows, RESULTS / "tradeoff.png")
    shown = (
        "scene",
        "label",
        "status",
        "sigma",
        "sigma_error",
        "p_center_error",
        "reference_u",
        "wall_s",
        "speedup",
        "load",
        "reused",
    )
    widths = [max(len(c), *(len(_fmt(r.get(c, ""))) for r in rows)) for c in shown]
    print("  ".join(c.ljust(w) for c, w in zip(shown, widths)))
    for r in rows:
        print("  ".join(_fmt(r.get(c, "")).ljust(w) for c, w in zip(shown, widths)))
    for name, ref in references.items():
        if ref:
            print(
                f"reference {name}: Sigma {ref['sigma']:.5g} +- {ref['sigma_u']:.2g} ({ref['sigma_status']}, "
                f"{ref['ladder']})"
            )
        else:
            print(
                f"reference {name}: ladder {ladders[name]} not finished; the finest finished 3D run instead"
            )
    if args.write_table:
        table = write_table(rows, references, TABLE)
        print(
            f"wrote {TABLE} ({len(table['options'])} options, scenes {', '.join(table['scenes']) or 'none'})"
        )
    print(f"written {RESULTS / 'tradeoff.csv'}, .json, .png")


if __name__ == "__main__":
    main()
