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
    from .scenario_io import bundled_scenarios

    items = bundled_scenarios()
    width = max((len(n) for n in items), default=0)
    for name, desc in items.items():
        mark = " (default)" if name == DEFAULT_SCENARIO else ""
        print(f"{name.ljust(width)}  {desc}{mark}")
    return 0


def _cmd_check(args) -> int:
    """Load and validate the scenario, then build its diagram without a results folder, set the
    initial conditions and evaluate the initial state once (no simulation): a scenario that
    passes ``check`` builds in ``run``.  Build errors exit 2 naming the field."""
    from .builders import BuildError, check_build
    from .scenario_io import load_scenario, short_text

    s = load_scenario(args.scenario, _overrides(args))
    label = short_text(args.scenario, 300)
    rc = s.rod_control
    meshcat = None
    if s.outputs.meshcat or s.outputs.replay or (rc.kind == "teleoperation" and rc.input == "keyboard"):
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
            Eh = tissue_hydroelastic_modulus(env.youngs_modulus, env.poisson_ratio, thickness=h)
            line += f", E {env.youngs_modulus:.3g} Pa -> hydroelastic modulus {Eh:.3g} Pa"
        print(line)
    if env.model == "deformable":  # the FEM patch (docs/deformable.md)
        from .builders.deformable import build_deformable_mesh

        v, t, walls, fixed, _ = build_deformable_mesh(env)
        print(f"  deformable FEM tissue: {len(t)} tets, {len(v)} vertices (target {env.deformable.target_elements}), "
              f"{env.deformable.material_model}, held: {env.deformable.hold}")
    return 0


def _progress_bar(quiet: bool):
    """A tqdm bar on stderr (a terminal only): simulated time of the duration, RTF (simulated
    seconds per wall-clock second of the loop: tqdm's rate) and the time left.  Returns
    ``(callback(t, duration, wall), close())`` or ``(None, None)``."""
    if quiet or not sys.stderr.isatty():
        return None, None
    from tqdm import tqdm

    state: dict = {}

    def show(t, duration, wall):
        bar = state.get("bar")
        if bar is None:
            bar = state["bar"] = tqdm(total=duration, unit="s", file=sys.stderr, leave=True,
                                      bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} s simulated "
                                                 "[{elapsed}<{remaining}, RTF x{rate:.2f}]")
        bar.update(max(0.0, t - bar.n))

    def close():
        if "bar" in state:
            state["bar"].close()

    return show, close


def _cmd_run(args) -> int:
    from .results_folder import default_run_folder, prepare_results_folder
    from .runner import run_scenario
    from .scenario_io import load_scenario

    name = args.scenario or DEFAULT_SCENARIO
    say = (lambda *a, **k: None) if args.quiet else (lambda *a, **k: print(*a, **k, flush=True))
    say(f"magdrake run {name}: loading the scenario")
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
    say(f"{s.name}: building the diagram ({s.simulation.duration:g} s to simulate; results in {out})")
    progress, close = _progress_bar(args.quiet)
    try:
        m = run_scenario(s, out, meshcat=meshcat, quiet=args.quiet, progress=progress,
                         stage=None if args.quiet else (lambda text: say(f"  {text}")))
    finally:
        if close is not None:
            close()
    if not args.quiet:
        rtf = m.get("realtime_factor")
        build = m.get("build_time_s")
        loop = m.get("simulate_wall_time_s")
        print(f"{s.name}: status {m['status']}, simulated {m['sim_time_s']:.3f} s"
              + (f" in {loop:.2f} s of simulation loop (x{rtf:.2f} real time)" if loop and rtf else "")
              + (f", after {build:.2f} s of build" if build is not None else "")
              + f"; {m['wall_time_s']:.2f} s in all")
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
        return 0
    from .models.anatomy.procedural import ANATOMY_NAMES, generate_and_write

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
    ag = asub.add_parser("generate", help="regenerate a procedural anatomy (or 'all')")
    ag.add_argument("name")
    ag.add_argument("--out", required=True, help="folder to write the files to")
    a.set_defaults(func=_cmd_anatomy)
    return p


def main(argv=None) -> int:
    from .builders import BuildError
    from .scenario_io import ScenarioError

    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["sweep"]:  # its own option parser (magdrake/sweep.py)
        from .sweep import sweep_main

        return sweep_main(argv[1:])
    args = make_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ScenarioError, BuildError, ValueError, FileNotFoundError) as exc:
        print(f"magdrake: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a file or folder that cannot be read or written: name it
        where = exc.filename if exc.filename is not None else ""
        where = str(where) if len(str(where)) <= 200 else str(where)[:120] + "..."
        print(f"magdrake: error: {where + ': ' if where else ''}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("magdrake: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
