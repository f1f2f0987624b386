"""The ``macfsi`` command line.

Every command validates the scene (file + ``--set key=value`` overrides), including the
up-front feasibility check of ``run`` and ``sweep``, and its ``--out`` directory before it
does any expensive work. Exit status: 0 done; 1 a run or a sweep point did not finish;
2 bad input, with one line on stderr naming what is wrong (``invalid scene:`` the key, its
value and the valid range; ``invalid sweep file:``; ``sweep:`` a sweep that cannot start,
e.g. an unreachable scheduler; ``--out``/``run`` paths; a ``converge`` option such as
``--levels``, naming its valid values); 130 interrupted.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

from orchestrator.coupling.participants import ParticipantError
from orchestrator.outputs.layout import SUMMARY_FILE
from orchestrator.outputs.summary import FLOW_BALANCE_WARNING
from orchestrator.problem.accuracy import ExpectedError
from orchestrator.problem.scene import Scene, SceneError, describe_keys, load_scene

if TYPE_CHECKING:  # sweep pulls in the pool and Dask: imported where a command needs it
    from orchestrator.workflows.sweep import SweepOutcome

log = logging.getLogger("macfsi")


class CommandError(Exception):
    """Bad command-line input other than the scene (paths): one line, exit status 2."""


def check_out_dir(path: Path, flag: str = "--out") -> None:
    """Refuse an output directory that cannot be made or written, creating nothing.

    Parameters
    ----------
    path : Path
        The directory; it need not exist, but then its nearest existing ancestor must be a
        directory in which a directory can be made.
    flag : str
        How the message names the option.

    Raises
    ------
    CommandError
        ``path`` (or an ancestor) is a file, or the directory cannot be written (read-only,
        no permission, a pseudo-filesystem such as /proc).
    """
    probe = path
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        what = "is" if probe == path else f"is under {probe}, which is"
        raise CommandError(f"{flag} {path} {what} an existing file, not a directory")
    try:  # the only honest test of writability (root ignores permission bits; /proc lies)
        os.rmdir(tempfile.mkdtemp(prefix=".macfsi-probe-", dir=probe))
    except OSError as exc:
        raise CommandError(f"{flag} {path}: cannot write in {probe} ({exc.strerror or exc})") from None


def _scene_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("scene", type=Path, help="scene TOML file")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scene key, e.g. --set fluid.mu=2.0 (repeatable)",
    )


def cmd_keys(args: argparse.Namespace) -> int:
    print(describe_keys())
    return 0


def cmd_pi(args: argparse.Namespace) -> int:
    from orchestrator.problem.pi_groups import pi_groups

    groups = pi_groups(load_scene(args.scene, args.overrides))
    if args.json:
        print(json.dumps(groups.as_dict(), indent=2))
        return 0
    for key, value in groups.as_dict().items():
        if key != "regime":
            print(f"{key:<20} {value:.6g}" if isinstance(value, float) else f"{key:<20} {value}")
    print(f"regime: {groups.regime()}")
    from orchestrator.problem.fidelity import choose_fidelity

    choice = choose_fidelity(load_scene(args.scene, args.overrides))
    print(f"fidelity = auto would run: {choice.model} ({'; '.join(choice.reasons)})")
    return 0


def cmd_mesh(args: argparse.Namespace) -> int:
    from orchestrator.problem.mesh import plot_cross_section, scene_meshes, write_vtu

    scene = load_scene(args.scene, args.overrides)
    check_out_dir(args.out)
    meshes = scene_meshes(scene)
    args.out.mkdir(parents=True, exist_ok=True)
    write_vtu(meshes.solid, args.out / "solid_mesh.vtu")
    write_vtu(meshes.fluid, args.out / "fluid_mesh.vtu")
    plot_cross_section(meshes, args.out / "cross_section.png")
    print(meshes.section.describe())
    print(
        f"solid: {len(meshes.solid.hexes)} hexes, {len(meshes.solid.points)} nodes; "
        f"fluid: {len(meshes.fluid.cells)} cells; written to {args.out}"
    )
    return 0


def cmd_solid(args: argparse.Namespace) -> int:
    from orchestrator.models.dry import run_dry_cell

    scene = load_scene(args.scene, args.overrides)
    check_out_dir(args.out)
    result = run_dry_cell(scene, args.out, progress=not args.quiet)
    print(
        f"dry cell: {result.n_steps} steps in {result.wall_time_s:.1f} s; "
        f"peak |stress| {result.max_abs_stress / 1e6:.4g} MPa, "
        f"cavity volume change {100 * result.max_cavity_volume_change:.3g} %"
    )
    print(f"history: {result.history_path}\nsolid VTU series: {result.vtu_series}")
    return 0


def _scene_or_case(args: argparse.Namespace) -> tuple[Scene, Path, bool]:
    """``macfsi run`` takes a scene file or a case directory made by ``macfsi case``.

    Returns the scene, the run directory and whether it is the case directory itself.
    """
    from orchestrator.outputs.layout import checkpoint_path

    target: Path = args.scene
    if args.resume and not target.exists() and target.suffix != ".toml":
        raise CommandError(f"run {target} --resume: {target} does not exist, so there is no run to resume")
    if target.is_dir():
        scene_file = target / "scene.toml"
        if not scene_file.exists():
            raise CommandError(
                f"run {target}: the directory has no scene.toml, so it is not a "
                "case directory (make one with macfsi case)"
            )
        scene, out = load_scene(scene_file, args.overrides), args.out or target
        existing = out == target and not args.overrides
    elif args.out is None:
        raise CommandError("run: --out DIR is required when running a scene file")
    else:
        scene, out, existing = load_scene(target, args.overrides), args.out, False
    if args.resume and not out.is_dir():
        raise CommandError(f"run --resume --out {out}: {out} does not exist, so there is no run to resume")
    if args.resume and not checkpoint_path(out).exists():
        log.info("%s has no checkpoint: the run starts at step 0", out)
    check_out_dir(out)
    return scene, out, existing


def cmd_case(args: argparse.Namespace) -> int:
    from orchestrator.models.fsi import write_case_dir

    scene = load_scene(args.scene, args.overrides)
    check_out_dir(args.out)
    path = write_case_dir(scene, args.out)
    print(f"case written to {args.out}; run it with: bash {path}  (or macfsi run {args.out})")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from orchestrator.workflows.simulate import RunFailed, run_scene

    scene, out, existing = _scene_or_case(args)
    try:
        result = run_scene(scene, out, resume=args.resume, progress=not args.quiet, existing_case=existing)
    except (RunFailed, ParticipantError) as exc:
        print(f"macfsi: run failed: {exc}", file=sys.stderr)
        return 1
    s = result.summary
    fidelity = s.get("fidelity", {})
    print(
        f"model: {fidelity.get('model', '3d')}"
        + (
            f" (chosen by fidelity = auto: {'; '.join(fidelity['reasons'])})"
            if fidelity.get("requested") == "auto"
            else ""
        )
    )
    if "energy_dissipated" in s:
        print(
            f"Sigma = {s['efficiency']:.4f}  (energy dissipated {s['energy_dissipated']:.4g} "
            f"J/m^3 of {s['energy_input']:.4g} J/m^3 put in)"
        )
        change = s.get("efficiency_cycle_change", float("nan"))
        if math.isfinite(change):
            print(f"start-up transient: Sigma moved by {change:.1e} from the cycle a quarter period earlier")
        if "energy_balance_error" in s and "flow_balance_error" in s:
            print(
                f"balances: energy {s['energy_balance_error']:.1e} of the input; exit flow against "
                f"the cavity's volume rate {s['flow_balance_error']:.1e} of the peak flow at worst "
                f"(step {s['flow_balance_at']['step']}; bound {FLOW_BALANCE_WARNING:g})"
            )
        expected = s.get("expected_error")
        print(
            ExpectedError(**expected).describe()
            if expected
            else "expected Sigma error: not measured for this option (bench/tradeoff.py)"
        )
        print(f"hysteresis loop: {out / 'hysteresis.png'}")
    else:
        print(f"no efficiency: {s.get('note', 'no full cycle')}")
    if fidelity.get("model") == "slice":
        print(
            f"{s['steps']} steps in {s['wall_time_s']:.1f} s (section table "
            f"{s['time_split_s']['solid']:.1f} s)"
        )
    else:
        print(
            f"{s['steps']} steps, {s['mean_coupling_iterations']:.2f} coupling iterations per "
            f"step, {s['wall_time_s']:.0f} s"
        )
    print(f"summary: {out / SUMMARY_FILE}\nhistory: {result.history_path}")
    if fidelity.get("model", "3d") == "3d":
        print(f"ParaView: {out / 'fluid' / 'case.foam'} and {out / 'solid.pvd'}")
    return 0


def _interrupted(command: str, out: Path) -> int:
    """Say where a sweep-machinery command left its results after Ctrl-C; exit status 130."""
    print(
        f"macfsi: {command} interrupted; {out / 'results.csv'} holds the points done so "
        "far; rerun the same command to continue",
        file=sys.stderr,
    )
    return 130


def _outcome_line(outcome: SweepOutcome) -> str:
    """One line on what a sweep-machinery run did (its points run, skipped, not finished)."""
    failed = f": {', '.join(outcome.failed)}" if outcome.failed else ""
    return (
        f"{len(outcome.ran)} points run, {len(outcome.skipped)} already finished, "
        f"{len(outcome.failed)} not finished{failed}"
    )


def cmd_sweep(args: argparse.Namespace) -> int:
    import functools

    from orchestrator.workflows.sweep import POINTS_DIR, load_sweep, run_point, run_sweep

    check_out_dir(args.out)
    sweep = load_sweep(args.sweep)
    where = f"as Dask tasks on {args.scheduler}" if args.scheduler else f"{args.workers} at a time"
    print(
        f"sweep {sweep.name}: {len(sweep.points)} points, all valid; runs in "
        f"{args.out / POINTS_DIR}/<id>, {where}"
    )
    try:
        outcome = run_sweep(
            sweep,
            args.out,
            workers=args.workers,
            progress=not args.quiet,
            runner=functools.partial(run_point, loops=args.loops),
            scheduler=args.scheduler,
        )
    except KeyboardInterrupt:
        return _interrupted("sweep", args.out)
    print(_outcome_line(outcome))
    print(f"results: {outcome.results_path}")
    return 1 if outcome.failed else 0


def cmd_converge(args: argparse.Namespace) -> int:
    from orchestrator.workflows.converge import (
        DEFAULT_LEVELS,
        DEFAULT_STEPS,
        PLOT_FILE,
        REPORT_JSON,
        REPORT_MD,
        build_ladder,
        converge,
        ladder_sweep,
        parse_levels,
        parse_steps,
    )
    from orchestrator.workflows.sweep import POINTS_DIR

    if args.workers is not None and args.scheduler:
        raise CommandError(
            "converge: give --workers N or --scheduler ADDRESS, not both (on Dask the "
            "workers' threads set how many points run at once)"
        )
    if args.workers is not None and args.workers < 1:
        raise CommandError(f"--workers {args.workers}: must be >= 1")
    for text in args.overrides:
        key = text.partition("=")[0].strip()
        if key in ("numerics.mesh", "numerics.steps_per_cycle"):
            raise CommandError(f"--set {text}: the ladder sets {key}; give --levels or --steps instead")
    levels = parse_levels(args.levels or ",".join(DEFAULT_LEVELS))
    steps = parse_steps(args.steps or ",".join(map(str, DEFAULT_STEPS)), least=1)
    check_out_dir(args.out)
    ladder = build_ladder(load_scene(args.scene, args.overrides), levels, steps, args.fidelity)
    sweep = ladder_sweep(ladder)
    where = f"as Dask tasks on {args.scheduler}" if args.scheduler else f"{args.workers or 1} at a time"
    print(
        f"converge {ladder.scene.name} ({ladder.model} model): mesh {','.join(ladder.levels)} at "
        f"{ladder.steps[-1]} steps per cycle, time {','.join(map(str, ladder.steps))} on "
        f"{ladder.levels[-1]}; {len(sweep.points)} points, all valid; runs in {args.out / POINTS_DIR}/<id>, {where}"
    )
    for warning in ladder.warnings:
        log.warning("%s", warning)
    try:
        outcome, result = converge(
            ladder,
            args.out,
            workers=args.workers or 1,
            scheduler=args.scheduler,
            progress=not args.quiet,
            sweep=sweep,
        )
    except KeyboardInterrupt:
        return _interrupted("converge", args.out)
    for q in result.quantities.values():
        c = q.combined
        studies = "; ".join(
            f"{name}: {est.status}, p = {est.observed_order:.3g}, U = {est.uncertainty:.3g}"
            for name, est in (("mesh", q.mesh), ("time", q.time))
            if est is not None
        )
        if c is not None:
            print(
                f"{q.label} = {c.value:.5g} +- {c.uncertainty:.3g} ({100 * c.relative:.3g} %), "
                f"extrapolated {c.extrapolated:.5g} ({studies})"
            )
        else:
            print(f"{q.label}: no combined estimate ({studies or 'no study'})")
    print(_outcome_line(outcome))
    print(f"report: {args.out / REPORT_MD}, {args.out / REPORT_JSON}, {args.out / PLOT_FILE}")
    return 1 if outcome.failed else 0


def default_regression_set() -> Path:
    """``cases/regression`` of the working directory, else of the repository macfsi runs from."""
    from orchestrator.workflows.regress import SET_FILE

    here = Path("cases") / "regression"
    if (here / SET_FILE).exists():
        return here
    return Path(__file__).resolve().parents[2] / "cases" / "regression"


def cmd_regress(args: argparse.Namespace) -> int:
    from orchestrator.workflows.regress import (
        REPORT_MD,
        REPORT_XML,
        case_table_text,
        load_set,
        regress,
        table_text,
    )

    if args.workers is not None and args.scheduler:
        raise CommandError("regress: give --workers N or --scheduler ADDRESS, not both")
    if args.workers is not None and args.workers < 1:
        raise CommandError(f"--workers {args.workers}: must be >= 1")
    rset = load_set(args.suite or default_regression_set(), args.baseline).select(args.cases)
    if args.ci:
        rset = rset.select([c.name for c in rset.cases if c.ci])
    check_out_dir(args.out)
    check_out_dir(rset.baselines, "--baseline")
    what = "writing the baselines" if args.update else f"against {rset.baselines}"
    print(f"regress: {len(rset.cases)} cases ({', '.join(c.name for c in rset.cases)}), {what}")
    try:
        result = regress(
            rset,
            args.out,
            update=args.update,
            workers=args.workers or 1,
            scheduler=args.scheduler,
            progress=not args.quiet,
            resume=args.resume,
        )
    except KeyboardInterrupt:
        print("macfsi: regress interrupted; continue with the same command and --resume", file=sys.stderr)
        return 130
    if args.update:
        missing = [c.name for c in rset.cases if c.name not in result.updated]
        print(f"baselines written: {', '.join(result.updated) or 'none'} in {rset.baselines}")
        if missing:
            print(
                f"not written (only a finished or closed run makes a baseline): {', '.join(missing)}; "
                f"see {args.out / 'results.csv'}",
                file=sys.stderr,
            )
        return 1 if missing else 0
    print(case_table_text(result.checks, rset), end="")
    if result.failed:
        print(table_text(result.failed), end="")
    n_cases = len({c.case for c in result.failed})
    print(
        f"{len(result.checks)} quantities of {len(rset.cases)} cases compared: "
        + (f"{len(result.failed)} regressions in {n_cases} cases" if result.failed else "no regression")
    )
    print(f"report: {args.out / REPORT_MD}, {args.out / REPORT_XML}")
    return 1 if result.failed else 0


def cmd_optimum(args: argparse.Namespace) -> int:
    from orchestrator.workflows.optimum import PLOT_FILE, REPORT_JSON, REPORT_MD, optimum, parse_range

    scene = load_scene(args.scene, args.overrides)
    lo = hi = None
    if args.range:
        lo, hi = parse_range(scene, args.over, args.range)
    check_out_dir(args.out)
    try:
        result = optimum(
            scene,
            args.out,
            key=args.over,
            lo=lo,
            hi=hi,
            fidelity=args.fidelity,
            confirm=args.confirm,
            workers=args.workers,
            rtol=args.rtol,
            confirm_levels=args.confirm_levels,
        )
    except KeyboardInterrupt:
        print(
            f"macfsi: optimum interrupted; rerun the same command: {args.out} keeps the finished runs",
            file=sys.stderr,
        )
        return 130
    s = result.search
    print(f"{result.key}: {s.status}: {s.message}")
    if s.flat_range:
        print(
            f"optimum {result.key} = {s.x:.5g}, Sigma = {s.value:.5g}; within 1 %: {s.flat_range[0]:.5g} ... {s.flat_range[1]:.5g}"
        )
    elif s.x == s.x:
        print(f"best {result.key} = {s.x:.5g}, Sigma = {s.value:.5g}")
    print(
        f"closure margin at the optimum: {result.closure_margin:.3g} of the half gap; {len(result.evaluations)} runs"
    )
    for e in result.confirm:
        print(f"3D at {result.key} = {e.x:.5g}: {e.status}, Sigma {e.sigma:.5g}")
    c = result.confirm_error
    if c is not None and c.estimate is not None:
        est = c.estimate
        inside = "inside" if c.inside else "outside"
        print(
            f"3D ladder {','.join(c.levels)} at the optimum: Sigma {est.fine:.5g} +- {est.uncertainty:.3g} "
            f"({est.status}), extrapolated {est.extrapolated:.5g}; {c.reference_model} Sigma "
            f"{c.reference:.5g} is {inside} the band (report: {c.out}/report.md)"
        )
    elif c is not None:
        print(f"3D ladder {','.join(c.levels)} at the optimum: {c.rule} (report: {c.out}/report.md)")
    print(f"report: {args.out / REPORT_MD}, {args.out / REPORT_JSON}, {args.out / PLOT_FILE}")
    return 0 if s.status != "infeasible" else 1


def cmd_report(args: argparse.Namespace) -> int:
    from orchestrator.workflows.report import REPORT_JSON, REPORT_MD, ReportError, write_report

    try:
        _, text = write_report(args.dir, tolerance=args.tolerance)
    except ReportError as exc:
        print(f"macfsi: report: {exc}", file=sys.stderr)
        return 2
    print(text, end="")
    print(f"report: {args.dir / REPORT_MD}, {args.dir / REPORT_JSON}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="macfsi", description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("keys", help="list every scene key with its unit, default and range")
    p.set_defaults(func=cmd_keys)

    p = sub.add_parser("pi", help="dimensionless groups of a scene and the regime they imply")
    _scene_args(p)
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_pi)

    p = sub.add_parser("mesh", help="build the solid and fluid meshes; write VTU and a PNG")
    _scene_args(p)
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.set_defaults(func=cmd_mesh)

    p = sub.add_parser("case", help="write a case directory (scene, fluid case, meshes, run.sh)")
    _scene_args(p)
    p.add_argument("--out", type=Path, required=True, help="case directory")
    p.set_defaults(func=cmd_case)

    p = sub.add_parser("run", help="the coupled FSI run of a scene file or a case directory")
    _scene_args(p)
    p.add_argument("--out", type=Path, help="output directory (default: the case directory)")
    p.add_argument("--resume", action="store_true", help="continue from the last accepted step")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("solid", help="the dry cell (no fluid) through the reference load cycle")
    _scene_args(p)
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_solid)

    p = sub.add_parser("sweep", help="run the points of a sweep file (a grid over scene keys)")
    p.add_argument("sweep", type=Path, help="sweep TOML file (see orchestrator/sweep.py)")
    p.add_argument("--out", type=Path, required=True, help="sweep directory")
    p.add_argument("--workers", type=int, default=1, help="points run at a time (default 1)")
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run the points on the Dask cluster of this scheduler (tcp://host:8786) "
        "instead of the local pool; --out must be on a filesystem shared by all "
        "workers",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--loops",
        action="store_true",
        help="draw each point's hysteresis loop (points/<id>/hysteresis.png; off: a third "
        "of a cached slice point's time, and history.csv holds the loop)",
    )
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser(
        "converge",
        help="mesh and time ladders of a scene: observed orders, extrapolated values, GCI bands",
    )
    _scene_args(p)
    p.add_argument("--out", type=Path, required=True, help="ladder directory (rerun to resume)")
    p.add_argument(
        "--levels",
        help="mesh levels coarse to fine, comma-separated (default coarse,medium,fine; "
        "draft is outside their refinement family)",
    )
    p.add_argument(
        "--steps", help="steps per cycle, increasing (default 18,36,72; one value: a mesh study alone)"
    )
    p.add_argument(
        "--fidelity", metavar="3d|slice", help="the model (default: the scene's; auto resolved once)"
    )
    p.add_argument("--workers", type=int, help="points run at a time (default 1)")
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run the points on the Dask cluster of this scheduler instead of the local pool",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_converge)

    p = sub.add_parser("regress", help="run the regression set and compare with its stored baselines")
    p.add_argument("cases", nargs="*", help="cases of the set to run (default: all)")
    p.add_argument(
        "--suite",
        type=Path,
        help="the set: a regression.toml or its directory (default cases/regression)",
    )
    p.add_argument("--baseline", type=Path, help="baseline directory (default: the set's)")
    p.add_argument("--update", action="store_true", help="rewrite the baselines from this run")
    p.add_argument("--ci", action="store_true", help="only the cheap cases CI runs")
    p.add_argument(
        "--out", type=Path, default=Path("regress-out"), help="run directory (default regress-out)"
    )
    p.add_argument("--resume", action="store_true", help="continue an interrupted regress run in --out")
    p.add_argument("--workers", type=int, help="cases run at a time (default 1)")
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run the cases on the Dask cluster of this scheduler instead of the local pool",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_regress)

    p = sub.add_parser("optimum", help="the maximum of Sigma over omega*mu (or another scene key)")
    _scene_args(p)
    p.add_argument("--out", type=Path, required=True, help="study directory (rerun to resume)")
    p.add_argument("--over", default="omega_mu", help="omega_mu (default) or a scalar scene key")
    p.add_argument("--range", help="LO,HI (default for omega_mu: 10 pi Pa,2000 pi Pa)")
    p.add_argument("--fidelity", default="slice", help="model of the search: slice (default), 3d, auto")
    p.add_argument(
        "--confirm",
        action="store_true",
        help="run the 3D model at the optimum and its neighbours, and a 3D mesh ladder at the "
        "optimum (converge's GCI band, in OUT/confirm/gci)",
    )
    p.add_argument(
        "--confirm-levels",
        metavar="LEVELS",
        help="with --confirm: the ladder's mesh levels, coarse to fine, comma-separated "
        "(default: the scene's level and the next coarser; draft,coarse for draft)",
    )
    p.add_argument("--rtol", type=float, default=0.05, help="final bracket width (relative; default 0.05)")
    p.add_argument("--workers", type=int, default=1, help="runs at a time (default 1)")
    p.set_defaults(func=cmd_optimum)

    p = sub.add_parser("report", help="similarity checks, plots and tables of a sweep directory")
    p.add_argument("dir", type=Path, help="sweep directory (made by macfsi sweep)")
    p.add_argument(
        "--tolerance",
        type=float,
        metavar="X",
        help="relative RMS tolerance of the similarity checks (default 0.02)",
    )
    p.set_defaults(func=cmd_report)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO, format="%(levelname)s %(name)s: %(message)s"
    )
    from orchestrator.outputs.checkpoint import CheckpointError
    from orchestrator.workflows.converge import ConvergeError
    from orchestrator.workflows.optimum import OptimumError
    from orchestrator.workflows.regress import RegressError
    from orchestrator.workflows.sweep import SweepError, SweepFileError

    try:
        return args.func(args)
    except ConvergeError as exc:
        message = str(exc)
    except RegressError as exc:
        message = f"regress: {exc}"
    except OptimumError as exc:
        message = f"optimum: {exc}"
    except SceneError as exc:
        message = f"invalid scene: {exc}"
    except SweepFileError as exc:
        message = f"invalid sweep file: {exc}"
    except SweepError as exc:
        message = f"sweep: {exc}"
    except CommandError as exc:
        message = str(exc)
    except CheckpointError as exc:
        message = f"cannot resume: {exc}"
    print(f"macfsi: {message}", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
