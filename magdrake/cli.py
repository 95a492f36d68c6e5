"""The ``magdrake`` command line.

  magdrake list                               bundled scenarios, one line each
  magdrake check SCENARIO [--set k=v ...]     validate without running
  magdrake run [SCENARIO] [--out DIR] [--set k=v ...] [--duration S] [--meshcat] [--realtime R] [--replay]
  magdrake sweep STUDY [--workers N | --scheduler ADDRESS] [--out DIR] [--resume]
  magdrake report RUN_DIR [RUN_DIR ...] [--out FILE]
  magdrake export RUN_DIR --format parquet|csv [--out PATH]
  magdrake anatomy inspect FILE [--scale S] [--unit mm]
  magdrake anatomy centerline FILE [--scale S] [--unit mm] --out FILE.csv
  magdrake anatomy generate NAME|all --out DIR

SCENARIO is a bundled name or a path to a YAML file; ``run`` without one uses the bundled
default.  User errors end with a one-paragraph message and exit code 2, never a traceback;
a diverged or failed run exits 1 after writing what it logged.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

DEFAULT_SCENARIO = "case3_dual_arm"


def _overrides(args) -> list[str]:
    sets = list(args.set or [])
    if getattr(args, "duration", None) is not None:
        sets.append(f"simulation.duration={args.duration}")
    return sets


def _cmd_list(args) -> int:
    import csv
    from importlib import resources

    from .scenario_io import bundled_scenarios

    items = bundled_scenarios()
    # typical time of a headless run at the scenario's duration: build + loop CPU time, which is its wall
    # time on an idle machine (benchmarks/scenario_wall_times.py --write; magdrake/scenarios/wall_times.csv)
    table = resources.files("magdrake.scenarios").joinpath("wall_times.csv")
    rows = csv.DictReader(l for l in table.read_text().splitlines() if not l.startswith("#")) if table.is_file() else []
    wall = {r["scenario"]: float(r["typical_wall_s"]) for r in rows}
    width = max((len(n) for n in items), default=0)
    print(f"{'scenario'.ljust(width)}  {'run time':>8s}  description  (run time: build + simulation of a headless "
          f"'magdrake run' on an idle 2-core machine, its CPU time; starting Python and writing the report add ~10 s)")
    for name, desc in items.items():
        mark = " (default)" if name == DEFAULT_SCENARIO else ""
        w = wall.get(name)
        t = "?" if w is None else f"~{w:.0f} s" if w < 90 else f"~{w / 60:.0f} min"
        print(f"{name.ljust(width)}  {t:>8s}  {desc}{mark}")
    return 0


def _cmd_check(args) -> int:
    """Load and validate the scenario, then build its diagram without a results folder, set the
    initial conditions and evaluate the initial state once (no simulation): a scenario that
    passes ``check`` builds in ``run``.  Build errors exit 2 naming the field."""
    from .builders import BuildError, check_build
    from .scenario_io import load_scenario
    from .scenario_io.errors import short_text

    s = load_scenario(args.scenario, _overrides(args))
    label = short_text(args.scenario, 300)
    rc = s.rod_control
    meshcat = None
    if s.outputs.meshcat or s.outputs.replay or (rc.kind == "teleoperation" and rc.input in ("keyboard", "gamepad")):
        try:  # as 'run' does (a keyboard-driven rod needs one to build; run it with --meshcat)
            from .systems.visualization import open_meshcat

            meshcat = open_meshcat()  # loopback only (Drake's Meshcat() listens on every interface)
        except RuntimeError as exc:
            raise BuildError(f"{label}: cannot start Meshcat for the check: {exc}") from None
    try:
        info = check_build(s, meshcat=meshcat)
    except BuildError as exc:
        raise BuildError(f"{label}: cannot be built: {exc}") from None
    print(f"{label}: ok ({len(s.robots)} robot(s), {len(s.actuators)} actuator(s), "
          f"{s.simulation.duration} s at time step {s.plant_config.time_step} s)")
    print(f"  diagram built and initial state evaluated in {info['build_time_s']:.2f} s: {info['systems']} systems, "
          f"{info['positions']} plant positions")
    env = s.environment
    if env.anatomy not in ("none", "floor"):
        import numpy as np

        from .builders.anatomy import contact_method, load_environment_anatomy

        a = load_environment_anatomy(env)
        v = a.tet_vertices if len(a.tet_vertices) else a.wall_vertices
        size = np.ptp(v, axis=0)
        line = (f"  anatomy {env.anatomy}: {env.model}, contact {contact_method(env, a)}, "
                f"{'fixed' if env.fixed else f'free ({env.mass} kg)'}, size {size[0]:.3g} x {size[1]:.3g} x "
                f"{size[2]:.3g} m, {len(a.wall_faces)} wall triangles, {len(a.tets)} tets")
        if env.model == "soft":
            from .plant.anatomy_contact import tissue_hydroelastic_modulus

            h = env.wall_thickness or float(a.params.get("wall_thickness") or 0.002)
            if getattr(env, "compliance", "tissue") == "robot":  # rigid wall; the robots get E_c/h * r
                line += (f", E {env.youngs_modulus:.3g} Pa over {h:.3g} m: robot-side compliance "
                         f"(pressure slope E_c/h, docs/contact.md)")
            else:
                Eh = tissue_hydroelastic_modulus(env.youngs_modulus, env.poisson_ratio, thickness=h)
                line += f", E {env.youngs_modulus:.3g} Pa -> hydroelastic modulus {Eh:.3g} Pa"
        print(line)
    if env.model == "deformable":  # the FEM patch (docs/deformable.md)
        from .builders.deformable import build_deformable_mesh

        v, t, walls, fixed, _ = build_deformable_mesh(env)
        print(f"  deformable FEM tissue: {len(t)} tets, {len(v)} vertices (target {env.deformable.target_elements}), "
              f"{env.deformable.material_model}, held: {env.deformable.hold}")
    return 0


def progress_reporter(quiet: bool, stream=None):
    """Progress of the simulation loop: simulated time of the duration, RTF (simulated seconds per
    wall-clock second of the loop) and the time left.  On a terminal a tqdm bar on stderr (its
    rate is the RTF); otherwise (a log file, a pipe) one plain line on stdout per tenth of the
    duration, so logs get no carriage returns.  Returns ``(callback(t, duration, wall), close())``
    or ``(None, None)`` with ``quiet``."""
    if quiet:
        return None, None
    stream = sys.stderr if stream is None else stream
    if not stream.isatty():
        return progress_lines()
    from tqdm import tqdm

    state: dict = {}

    def show(t, duration, wall):  # wall: s of the simulation loop so far (the build excluded)
        bar = state.get("bar")
        if bar is None:
            bar = state["bar"] = tqdm(total=duration, unit="s", file=stream, leave=True, dynamic_ncols=True,
                                      bar_format="{l_bar}{bar}| {n:.3g}/{total:.3g} s simulated "
                                                 "[{elapsed}<{remaining} left{postfix}]")
        if wall > 0:
            bar.set_postfix_str(f"RTF x{t / wall:.2f}", refresh=False)
        bar.update(max(0.0, t - bar.n))

    def close():
        if "bar" in state:
            state["bar"].close()

    return show, close


def progress_lines():
    """The non-terminal progress: a line per tenth of the duration (see :func:`progress_reporter`)."""
    state = {"next": 0.1}

    def show(t, duration, wall):  # wall: s of the simulation loop so far (the build excluded)
        if duration <= 0 or t < state["next"] * duration - 1e-12:
            return
        while state["next"] * duration <= t + 1e-12:
            state["next"] += 0.1
        rtf = t / wall if wall > 0 else float("inf")
        left = (duration - t) / rtf if rtf > 0 else float("inf")
        print(f"  simulated {t:.3g} of {duration:g} s ({100 * t / duration:.0f} %), RTF x{rtf:.2f} "
              f"(simulated s per loop wall s), about {left:.0f} s left", flush=True)

    return show, None


def _cmd_run(args) -> int:
    from .results_folder import default_run_folder, prepare_results_folder
    from .runner import run_scenario
    from .scenario_io import load_scenario

    name = args.scenario or DEFAULT_SCENARIO
    say = (lambda *a, **k: None) if args.quiet else (lambda *a, **k: print(*a, **k, flush=True))
    if not getattr(args, "first_line_said", False):  # main() says it before the heavy imports
        say(_first_line(args))
    run_sets = [f"simulator_config.target_realtime_rate={args.realtime}"] if args.realtime is not None else []
    run_sets += ["outputs.replay=true"] if args.replay else []
    s = load_scenario(name, _overrides(args) + run_sets)
    out = prepare_results_folder(Path(args.out) if args.out else default_run_folder(s.name),
                                 overwrite=args.overwrite)
    meshcat = None
    if args.meshcat or s.outputs.meshcat or s.outputs.replay:
        from .systems.visualization import open_meshcat

        # A local server (loopback unless --host); no browser needed (a --replay run can be headless).
        meshcat = open_meshcat(host=args.host)
        if args.meshcat or s.outputs.meshcat:
            print(f"Meshcat: {meshcat.web_url()}", flush=True)
    live = None
    if meshcat is not None and (args.meshcat or s.outputs.meshcat) and not args.no_live_plots:
        from .live_plots import LivePlotServer

        live = LivePlotServer(host=args.host)  # the Meshcat host: loopback unless --host
        print(f"Live plots: {live.url} (also linked from the Meshcat controls)", flush=True)
    say(f"{s.name}: building the diagram ({s.simulation.duration:g} s to simulate; results in {out})")
    progress, close = progress_reporter(args.quiet)
    try:
        m = run_scenario(s, out, meshcat=meshcat, quiet=args.quiet, progress=progress,
                         stage=None if args.quiet else (lambda text: say(f"  {text}")), live_plots=live)
    finally:
        if close is not None:
            close()
        if live is not None:
            live.close()
    if not args.quiet:
        print(summary_line(s.name, m))
        for robot, r in m.get("robots", {}).items():
            if "position_rms_m" in r:
                print(f"  {robot}: position RMS {1e3 * r['position_rms_m']:.3f} mm, "
                      f"max {1e3 * r['position_max_m']:.3f} mm; orientation RMS {r['orientation_rms_deg']:.3f} deg")
        for e in m.get("events", [])[:10]:
            print(f"  event t={e['time']:.3f} s {e['kind']}: {e['detail']}")
        if m["message"]:
            print(f"  {m['message']}")
        print(f"results: {out}")
    if m["status"] == "interrupted":
        from .runner import SIGNAL_EXIT_CODES

        code = next((c for sig, c in SIGNAL_EXIT_CODES.items() if sig.name == m.get("signal")), 130)
        print(f"magdrake: {m['message']}; results in {out}", file=sys.stderr)
        return code
    if not args.no_report:
        try:
            from .analysis.report import write_report

            path = write_report([out])
            if not args.quiet:
                print(f"report: {path}")
        except Exception as exc:  # the run's files are written; a report problem must not hide them
            print(f"magdrake: warning: report not written: {exc}", file=sys.stderr)
    return 0 if m["status"] == "ok" else 1


def summary_line(name: str, m: dict) -> str:
    """``<name>: status ok, simulated 32 s; build 16.0 s + simulation loop 135.9 s = 151.9 s;
    RTF x0.24 (simulated time / loop wall-clock time, build excluded)``."""
    rtf, build, loop = m.get("realtime_factor"), m.get("build_time_s"), m.get("simulate_wall_time_s")
    parts = [f"{name}: status {m['status']}, simulated {m['sim_time_s']:.3f} s"]
    times = []
    if build is not None:
        times.append(f"build {build:.2f} s")
    if loop:
        times.append(f"simulation loop {loop:.2f} s")
    parts.append(" + ".join(times) + f" = {m['wall_time_s']:.2f} s wall clock" if times
                 else f"{m['wall_time_s']:.2f} s wall clock")
    if loop and rtf:
        parts.append(f"RTF x{rtf:.2f} (simulated time / simulation-loop wall time, build excluded)")
    return "; ".join(parts)


def _first_line(args) -> str:
    return f"magdrake run {args.scenario or DEFAULT_SCENARIO}: loading the scenario (Drake and the models load first)"


def _cmd_anatomy(args) -> int:
    if args.anatomy_command == "inspect":
        from .models.anatomy.inspect import inspect_file

        print(inspect_file(args.file, scale=args.scale, unit=args.unit))
        return 0
    if args.anatomy_command == "centerline":
        from .models.anatomy.centerline_extraction import centerline_file

        out_dir = Path(args.out).resolve().parent
        if not out_dir.is_dir():  # refuse before a long extraction, not after it
            raise ValueError(f"--out {args.out}: folder {out_dir} does not exist")
        src = Path(args.file)
        # stage lines (with times) on stderr for large meshes (>= 10 MB: about 200 000 binary
        # STL triangles), or always with --progress
        show = args.progress or (src.is_file() and src.stat().st_size >= 10_000_000)

        def progress(stage, seconds, detail):
            if show:
                print(f"centerline: {stage} {seconds:.1f} s ({detail})", file=sys.stderr, flush=True)

        try:
            graph = centerline_file(src, args.out, scale=args.scale, unit=args.unit,
                                    voxel_size=args.voxel_size, progress=progress)
        except MemoryError:
            raise ValueError(f"{src}: ran out of memory voxelising the lumen; pass a larger "
                             "--voxel-size (metres)") from None
        print(graph.summary() if hasattr(graph, "summary") else f"wrote {args.out}")
        print(f"centerline written to {args.out} (x_m, y_m, z_m, radius_m, branch_id)")
        if args.report:
            import json

            Path(args.report).write_text(json.dumps(graph.info.get("pruning", {}), indent=1) + "\n")
            print(f"pruning report written to {args.report}")
        return 0
    from .models.anatomy.params import ANATOMY_NAMES
    from .models.anatomy.procedural import generate_and_write

    names = list(ANATOMY_NAMES) if args.name == "all" else [args.name]
    for name in names:
        if name not in ANATOMY_NAMES:
            raise ValueError(f"unknown anatomy '{name}': expected one of {', '.join(ANATOMY_NAMES)} or 'all'")
        files = generate_and_write(name, args.out)
        print(f"{name}: " + ", ".join(str(f) for f in files.values()))
    return 0


def _cmd_report(args) -> int:
    from .analysis.report import write_report

    path = write_report(args.run_dirs, out=args.out, embed_images=not args.link_images)
    print(f"report: {path}")
    return 0


def _cmd_export(args) -> int:
    from .analysis.export import export_run

    files = export_run(args.run_dir, format=args.format, out=args.out)
    for name, path in files.items():
        print(f"{name}: {path}")
    return 0


def make_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="magdrake", description="Simulate magnetically navigated medical robots.")
    sub = p.add_subparsers(dest="command", required=True)

    sub.add_parser("list", help="list bundled scenarios").set_defaults(func=_cmd_list)

    c = sub.add_parser("check", help="validate a scenario without running it")
    c.add_argument("scenario", help="bundled scenario name or YAML path")
    c.add_argument("--set", action="append", metavar="PATH=VALUE", help="override a field (repeatable)")
    c.set_defaults(func=_cmd_check)

    r = sub.add_parser("run", help="run a scenario headless and write a results folder")
    r.add_argument("scenario", nargs="?", help=f"bundled scenario name or YAML path (default: {DEFAULT_SCENARIO})")
    r.add_argument("--out", help="results folder (default: runs/<name>-<timestamp>); must be new or empty")
    r.add_argument("--overwrite", action="store_true",
                   help="empty an existing results folder given by --out before the run")
    r.add_argument("--host", default="127.0.0.1",
                   help="address the Meshcat server listens on (default 127.0.0.1, loopback only; "
                        "another address exposes the viewer to the network and prints a warning)")
    r.add_argument("--set", action="append", metavar="PATH=VALUE", help="override a field (repeatable)")
    r.add_argument("--duration", type=float, help="override simulation.duration (s)")
    r.add_argument("--meshcat", action="store_true", help="serve a live Meshcat view on localhost")
    r.add_argument("--realtime", type=float, metavar="R",
                   help="pace the simulation to R x wall-clock time (sets simulator_config.target_realtime_rate; 1 = real time)")
    r.add_argument("--replay", action="store_true",
                   help="record the Meshcat view and save replay.html in the results folder (sets outputs.replay)")
    r.add_argument("--quiet", action="store_true", help="print nothing but errors")
    r.add_argument("--no-live-plots", action="store_true",
                   help="with --meshcat, do not serve the live plot page (position error, field, forces, commands)")
    r.add_argument("--no-report", action="store_true", help="do not write report.html and plots/ at the end")
    r.set_defaults(func=_cmd_run)

    sw = sub.add_parser("sweep", help="run a design study (parameter sweep or optimisation) on Dask",
                        add_help=False)
    sw.add_argument("sweep_args", nargs=argparse.REMAINDER,
                    help="STUDY [--workers N | --scheduler ADDRESS] [--out DIR] [--resume] (see 'magdrake sweep -h')")
    sw.set_defaults(func=lambda args: __import__("magdrake.sweep", fromlist=["sweep_main"]).sweep_main(args.sweep_args))

    rp = sub.add_parser("report", help="write report.html for a run, or a comparison of several runs")
    rp.add_argument("run_dirs", nargs="+", metavar="RUN_DIR")
    rp.add_argument("--out", help="HTML file to write (default: in the run folder / the runs' parent)")
    rp.add_argument("--link-images", action="store_true", help="link the PNGs instead of embedding them")
    rp.set_defaults(func=_cmd_report)

    ex = sub.add_parser("export", help="export a run's time series, errors and events")
    ex.add_argument("run_dir")
    ex.add_argument("--format", choices=["parquet", "csv"], default="parquet")
    ex.add_argument("--out", help="file (.parquet/.csv: time series only) or folder (default: RUN_DIR/export)")
    ex.set_defaults(func=_cmd_export)

    a = sub.add_parser("anatomy", help="inspect, extract centerlines of, or generate anatomies")
    asub = a.add_subparsers(dest="anatomy_command", required=True)
    ai = asub.add_parser("inspect", help="print the mesh report of a surface or volume mesh")
    ai.add_argument("file")
    ai.add_argument("--scale", type=float, default=1.0, help="multiplies coordinates (after --unit)")
    ai.add_argument("--unit", choices=["m", "cm", "mm"], help="length unit of the file")
    ac = asub.add_parser("centerline", help="extract the centerline of a tubular surface mesh to CSV")
    ac.add_argument("file")
    ac.add_argument("--scale", type=float, default=1.0, help="multiplies coordinates (after --unit)")
    ac.add_argument("--unit", choices=["m", "cm", "mm"], help="length unit of the file")
    ac.add_argument("--out", required=True, help="CSV to write (x_m, y_m, z_m, radius_m, branch_id)")
    ac.add_argument("--voxel-size", type=float, metavar="M",
                    help="voxel edge in metres (default: 1/8 of the estimated smallest lumen diameter)")
    ac.add_argument("--progress", action="store_true",
                    help="print each stage and its time to stderr (automatic for files >= 10 MB)")
    ac.add_argument("--report", metavar="FILE.json",
                    help="also write what was pruned (spurs, points off the wall, radius floor; metres)")
    ag = asub.add_parser("generate", help="regenerate a procedural anatomy (or 'all')")
    ag.add_argument("name")
    ag.add_argument("--out", required=True, help="folder to write the files to")
    a.set_defaults(func=_cmd_anatomy)
    return p


def _is_input_error(exc: BaseException) -> bool:
    """A user error (exit 2): a scenario or build error, a bad value, a missing file.  The error
    classes are looked up only now, so that ``main`` prints its first line before Drake loads."""
    if isinstance(exc, (ValueError, FileNotFoundError)):
        return True
    kinds = [getattr(sys.modules.get(m), n, None) for m, n in
             (("magdrake.builders.errors", "BuildError"), ("magdrake.scenario_io", "ScenarioError"))]
    return any(k is not None and isinstance(exc, k) for k in kinds)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["sweep"]:  # its own option parser (magdrake/sweep.py)
        from .sweep import sweep_main

        return sweep_main(argv[1:])
    args = make_parser().parse_args(argv)
    if args.command == "run" and not args.quiet:  # at once: Drake and the models take seconds to import
        print(_first_line(args), flush=True)
        args.first_line_said = True
    try:
        return args.func(args)
    except Exception as exc:
        if _is_input_error(exc):
            print(f"magdrake: error: {exc}", file=sys.stderr)
            return 2
        if not isinstance(exc, OSError):
            raise
        # a file or folder that cannot be read or written: name it
        where = exc.filename if exc.filename is not None else ""
        where = str(where) if len(str(where)) <= 200 else str(where)[:120] + "..."
        print(f"magdrake: error: {where + ': ' if where else ''}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("magdrake: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
