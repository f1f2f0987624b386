"""The speed-accuracy trade: mesh level x steps per cycle x coupling tolerance x fidelity.

For each scene (the default point and two more at small and large omega*mu) every
configuration of the plan runs as ``macfsi run`` would (``orchestrator.workflows.simulate.run_scene``,
each in its own process, ``--budget`` seconds at most) into
``bench/results/tradeoff/<scene>/<label>/``. Reported per run: Sigma, max p_center over the
steady cycle, the wall time, and the errors of both against the scene's reference run:
the finished 3D run of the finest mesh, then most steps, then tightest tolerance. A CSV
and JSON (``bench/results/tradeoff.{csv,json}``) and a Pareto plot (error vs wall time,
``bench/results/tradeoff.png``) are written.

Wall time of a run = the sum of its per-step wall times (``history.csv``, so a run resumed
after ``--budget`` stopped it counts every step once) plus, for the slice model, the
section-table build. A run directory whose run finished for the same resolved scene is
reused (``--fresh`` reruns everything); an unfinished one resumes. The machine is shared
and noisy: compare times measured in one invocation, and read the ``load`` column (the
1-minute load average when the run ended).

    python3 bench/tradeoff.py [--plan quick|full] [--scenes default small large]
                              [--budget 7200] [--fresh]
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
        "default": [
            ("3d", "draft", 36, 1e-4),
            ("3d", "coarse", 18, 1e-4),
            ("3d", "coarse", 36, 1e-3),
            ("3d", "coarse", 36, 1e-4),
            ("3d", "coarse", 36, 2.5e-5),
            ("3d", "medium", 36, 2.5e-5),
            *SLICES,
        ],
        "small": [
            ("3d", "draft", 36, 1e-4),
            ("3d", "coarse", 36, 1e-4),
            ("3d", "coarse", 36, 2.5e-5),
            *SLICES,
        ],
        "large": [
            ("3d", "draft", 36, 1e-4),
            ("3d", "coarse", 36, 1e-4),
            ("3d", "coarse", 36, 2.5e-5),
            *SLICES,
        ],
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
    "wall_s",
    "speedup",
    "load",
    "reference",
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


def _finished(out: Path, scene) -> bool:
    """The run in ``out`` finished for this resolved scene."""
    from orchestrator.problem.scene import scene_to_dict

    try:
        summary = json.loads((out / "summary.json").read_text())
        written = tomllib.loads((out / "scene.toml").read_text())
    except (OSError, ValueError):
        return False
    return summary.get("status") == "finished" and written == json.loads(json.dumps(scene_to_dict(scene)))


def run_one(scene_name: str, cfg: tuple, budget: float, fresh: bool) -> dict:
    from orchestrator.outputs.history import read_history
    from orchestrator.problem.scene import load_scene

    model, mesh, steps, tol = cfg
    name = label(*cfg)
    out = RESULTS / "tradeoff" / scene_name / name
    scene = load_scene(SCENE, overrides(scene_name, *cfg))
    if fresh and out.exists():
        shutil.rmtree(out)
    reused = _finished(out, scene)
    status = "finished" if reused else "running"
    history = out / "history.csv"
    if not reused and history.exists() and time.time() - history.stat().st_mtime < BUSY_S:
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
    }
    try:
        summary = json.loads((out / "summary.json").read_text())
        h = read_history(out / "history.csv")
    except (OSError, ValueError):
        return row | {"sigma": math.nan, "p_center_max": math.nan, "wall_s": math.nan}
    if status != "timeout":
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


def reference_of(rows: list[dict]) -> dict | None:
    """The finished 3D run of the finest mesh, then most steps, then tightest tolerance."""
    done = [r for r in rows if r["model"] == "3d" and r["status"] == "finished" and math.isfinite(r["sigma"])]
    if not done:
        return None
    return max(done, key=lambda r: (LEVELS.index(r["mesh"]), r["steps"], -float(r["tolerance"])))


def add_errors(rows: list[dict]) -> None:
    by_scene: dict[str, list[dict]] = {}
    for r in rows:
        by_scene.setdefault(r["scene"], []).append(r)
    for scene_rows in by_scene.values():
        ref = reference_of(scene_rows)
        for r in scene_rows:
            r["reference"] = ref["label"] if ref else ""
            ok = ref is not None and math.isfinite(r.get("sigma", math.nan))
            r["sigma_error"] = abs(r["sigma"] / ref["sigma"] - 1) if ok else math.nan
            r["p_center_error"] = abs(r["p_center_max"] / ref["p_center_max"] - 1) if ok else math.nan
            r["speedup"] = ref["wall_s"] / r["wall_s"] if ok and r["wall_s"] > 0 else math.nan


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
        pts = [
            r
            for r in rows
            if r["scene"] == scene
            and r["label"] != r["reference"]
            and math.isfinite(r["sigma_error"])
            and r["wall_s"] > 0
        ]
        for model, marker in (("3d", "s"), ("slice", "o")):
            sel = [r for r in pts if r["model"] == model]
            ax.scatter(
                [r["wall_s"] for r in sel],
                [max(r["sigma_error"], 1e-5) for r in sel],
                marker=marker,
                label=model,
                alpha=0.8,
            )
            for r in sel:
                ax.annotate(
                    r["label"].replace(f"{model}-", ""),
                    (r["wall_s"], max(r["sigma_error"], 1e-5)),
                    fontsize=6,
                    xytext=(3, 3),
                    textcoords="offset points",
                )
        front = [pts[i] for i in pareto([(r["wall_s"], r["sigma_error"]) for r in pts])]
        ax.plot(
            [r["wall_s"] for r in front],
            [max(r["sigma_error"], 1e-5) for r in front],
            "k--",
            lw=0.8,
            label="Pareto front",
        )
        ax.axhline(0.03, color="0.6", lw=0.8, ls=":", label="3 %")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ref = next((r["reference"] for r in pts), "")
        ax.set_title(f"{scene} (reference {ref})", fontsize=9)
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plan", choices=sorted(PLANS), default="full")
    ap.add_argument("--scenes", nargs="+", choices=list(SCENES), default=list(SCENES))
    ap.add_argument("--budget", type=float, default=7200.0, help="seconds per run at most")
    ap.add_argument("--fresh", action="store_true", help="rerun runs that already finished")
    args = ap.parse_args()

    # the slice runs first: seconds each, and their times are not disturbed by 3D runs
    plan = sorted(
        ((s, cfg) for s in args.scenes for cfg in PLANS[args.plan][s]), key=lambda sc: sc[1][0] != "slice"
    )
    rows = [run_one(s, cfg, args.budget, args.fresh) for s, cfg in plan]
    rows.sort(key=lambda r: (list(SCENES).index(r["scene"]), r["model"], LEVELS.index(r["mesh"]), r["steps"]))
    add_errors(rows)
    RESULTS.mkdir(exist_ok=True)
    write_csv(RESULTS / "tradeoff.csv", rows, list(COLUMNS))
    write_atomic(RESULTS / "tradeoff.json", json.dumps(rows, indent=1, default=str) + "\n")
    plot(rows, RESULTS / "tradeoff.png")
    shown = (
        "scene",
        "label",
        "status",
        "sigma",
        "sigma_error",
        "p_center_max",
        "p_center_error",
        "wall_s",
        "speedup",
        "load",
        "reused",
    )
    widths = [max(len(c), *(len(_fmt(r.get(c, ""))) for r in rows)) for c in shown]
    print("  ".join(c.ljust(w) for c, w in zip(shown, widths)))
    for r in rows:
        print("  ".join(_fmt(r.get(c, "")).ljust(w) for c, w in zip(shown, widths)))
    print(
        f"reference per scene: the finished 3D run of the finest mesh/steps/tolerance; "
        f"written {RESULTS / 'tradeoff.csv'}, .json, .png"
    )


if __name__ == "__main__":
    main()
