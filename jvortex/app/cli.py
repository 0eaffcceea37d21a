"""The ``jvortex`` command line.

``jvortex cases``
    lists the built-in cases (``*`` marks those with a validation).
``jvortex run CASE|FILE.toml [--set key=value ...] [--steps N] [--out FILE] [--resume] [--force]``
    runs a case or a run file (:mod:`jvortex.app.runfile`) with a progress bar,
    writes the HDF5 run file as it goes (layout in :mod:`jvortex.app.io`), its
    XDMF companion for ParaView and a PNG of the last snapshot.
    ``jvortex run --from results.h5`` reruns the configuration stored in a
    run file; ``--resume`` continues it from its last complete chunk.
``jvortex plot RESULTS.h5 [--index I]`` / ``jvortex animate RESULTS.h5 [--out F.gif] [--start I] [--stride K]``
    a snapshot with the bodies and the force history / a film of the vorticity.
``jvortex repair RESULTS.h5``
    rewrites the file of a killed run as a clean HDF5 file (ParaView).
``jvortex validate CASE [--quick] [--json] [--outdir DIR]``
    compares the case with its reference; exit status 1 when a check is
    outside its tolerance. ``CASE`` may be ``all``.
``jvortex bench NAME [--quick] [--json]``
    prints benchmark figures (:mod:`jvortex.app.bench`).
"""

from __future__ import annotations

import argparse
import json
import os
import sys

__all__ = ["main"]


def _cmd_cases(args):
    from jvortex.app import cases

    for name in cases.names():
        c = cases.get_case(name)
        mark = "*" if c.validate else " "
        print(f"{mark} {name:22s} {c.description}")
    print("\n* has a reference: jvortex validate CASE")
    return 0


class _Terminated(KeyboardInterrupt):
    """SIGTERM turned into an exception, so the run file is closed cleanly on the way out."""


def _on_sigterm(signum, frame):
    raise _Terminated()


def _resolved_run(args):
    """The resolved run configuration from the target (case or TOML file) or --from, then --set and the flags."""
    from jvortex.app import cases, runfile

    if (args.target is None) == (args.from_ is None):
        raise ValueError("give either a case or a run file (jvortex run CASE | FILE.toml) or --from RESULTS.h5, "
                         f"not {'both' if args.target else 'neither'}; cases are {cases.names()}")
    if args.from_ is not None:
        resolved = runfile.from_results(args.from_)
    elif args.target.endswith(".toml") or os.path.isfile(args.target):
        resolved = runfile.read_toml(args.target)
    else:
        if args.target not in cases.names():
            raise ValueError(f"case={args.target!r}: not a built-in case or a run file; cases are {cases.names()}")
        resolved = runfile.resolve({"case": args.target})
    resolved = runfile.apply_sets(resolved, args.set)
    if args.steps is not None:
        if args.steps < 1:
            raise ValueError(f"--steps {args.steps}: must be >= 1")
        runfile.set_entry(resolved, "steps", args.steps)
    if args.out is not None:
        runfile.set_entry(resolved, "output.path", args.out)
    elif args.from_ is not None and args.resume:
        runfile.set_entry(resolved, "output.path", args.from_)  # --from F --resume continues F itself
    if args.velocity:
        runfile.set_entry(resolved, "output.velocity", True)
    return runfile.resolve(resolved, source="the command line")


def _cmd_run(args):
    import signal

    from jvortex import __version__
    from jvortex.app import io, plotting, runfile
    from jvortex.app.runner import SimulationError, output_spec, run_setup

    resolved = _resolved_run(args)
    out = resolved["output"]["path"]
    setup = runfile.setup(resolved)
    cfg = setup.config
    attrs = {"case": resolved["case"], "run": resolved, "jvortex_version": __version__,
             "config": {"grid": cfg.grid.to_dict(), "kernel": cfg.kernel, "scheme": cfg.scheme, "remesh": cfg.remesh,
                        "max_shift": cfg.max_shift, "dt": float(setup.params.dt), "n_steps": setup.n_steps,
                        "save_every": setup.save_every}}
    spec = output_spec(setup, velocity=resolved["output"]["velocity"])
    start = None
    if args.resume and os.path.exists(out):
        stored = runfile.from_results(out, "--resume")
        diff = runfile.differences({**stored, "output": {**stored["output"], "path": None}},
                                   {**resolved, "output": {**resolved["output"], "path": None}})
        with io.open_run(out) as f:
            stored_config = json.loads(f.attrs["config"]) if "config" in f.attrs else {}
        diff += [f"config.{d}" for d in runfile.differences(stored_config, json.loads(json.dumps(attrs["config"])))]
        if diff:
            raise ValueError(f"--resume {out!r}: the file was written by another configuration; it differs in\n  "
                             + "\n  ".join(diff))
        writer = io.RunWriter(out, cfg.grid, spec, resume=True)
        start = io.read_state(out, setup.state)
        if start is not None and not args.no_progress:
            print(f"jvortex run: resuming {out} at step {int(start.step)} (t = {float(start.t):.6g})",
                  file=sys.stderr)
    else:
        if args.resume and not args.no_progress:
            print(f"jvortex run: --resume: {out} does not exist yet; starting it", file=sys.stderr)
        if args.resume and args.force:
            raise ValueError("--resume and --force: choose one (continue the file, or overwrite it)")
        writer = io.RunWriter(out, cfg.grid, spec, attrs, force=args.force)
    old = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        with writer:
            try:
                state, hist = run_setup(setup, writer, progress=not args.no_progress, desc=resolved["case"],
                                        start=start, velocity=resolved["output"]["velocity"])
            except SimulationError as e:
                print(f"jvortex run {resolved['case']}: stopped: {e}\nkept: {out}", file=sys.stderr)
                return 2
            except KeyboardInterrupt:
                n = writer.counts[0]
                print(f"jvortex run {resolved['case']}: interrupted; kept {out} with {n} complete chunks; "
                      f"continue with: jvortex run --from {out} --resume", file=sys.stderr)
                return 130
    finally:
        signal.signal(signal.SIGTERM, old)
    png = plotting.plot_run(out)
    summary = {"case": resolved["case"], "out": out, "xdmf": os.path.splitext(out)[0] + ".xmf", "png": png,
               "steps": int(state.step), "t": float(state.t), "wall_time_s": hist["wall_time"],
               "final": {k: (v[-1].tolist() if hasattr(v[-1], "tolist") else v[-1]) for k, v in hist.items()
                         if k not in ("t", "wall_time", "series") and len(v)}}
    print(json.dumps(summary, indent=2) if args.json else
          f"{resolved['case']}: {summary['steps']} steps to t = {summary['t']:.4g} in {summary['wall_time_s']:.1f} s\n"
          f"wrote {out} ({summary['xdmf']} for ParaView) and {png}")
    return 0


def _cmd_plot(args):
    from jvortex.app import plotting

    print(plotting.plot_run(args.results, index=args.index, out=args.out))
    return 0


def _cmd_animate(args):
    from jvortex.app import plotting

    print(plotting.animate_run(args.results, out=args.out, fps=args.fps, stride=args.stride, start=args.start))
    return 0


def _cmd_repair(args):
    from jvortex.app import io

    if not os.path.exists(args.results):
        raise ValueError(f"results={args.results!r}: no such file")
    print(f"{args.results}: {'repaired' if io.repair(args.results) else 'already clean'}")
    return 0


def _cmd_validate(args):
    from jvortex.app import cases

    names = [n for n in cases.names() if cases.get_case(n).validate] if args.case == "all" else [args.case]
    results, ok = [], True
    for name in names:
        case = cases.get_case(name)
        if case.validate is None:
            raise ValueError(f"case={name!r}: has no reference to validate against; cases with one: "
                             f"{[n for n in cases.names() if cases.get_case(n).validate]}")
        v = case.validate(quick=args.quick, outdir=args.outdir)
        results.append(v.to_dict())
        ok &= v.passed
        if not args.json:
            print(f"== {name}: {'PASS' if v.passed else 'FAIL'}   ({v.citation})")
            for c in v.checks:
                val = c.value if not isinstance(c.value, float) else f"{c.value:.4g}"
                print(f"  [{'ok' if c.passed else 'FAIL'}] {c.name}: {val}  (tolerance {c.tolerance})")
            if v.figure:
                print(f"  figure: {v.figure}")
    if args.json:
        print(json.dumps(results if len(results) > 1 else results[0], indent=2, default=float))
    return 0 if ok else 1


def _cmd_bench(args):
    from jvortex.app import bench

    if args.name not in bench.BENCHMARKS:
        raise ValueError(f"bench name={args.name!r}: available are {sorted(bench.BENCHMARKS)}")
    res = bench.BENCHMARKS[args.name](args.quick)
    if args.json:
        print(json.dumps(res, indent=2, default=float))
    else:
        print(f"== {res.get('name', args.name)}")
        for row in res.get("rows", []) + res.get("rollouts", []):
            print("  " + ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()))
        if res.get("notes"):
            print("  " + str(res["notes"]))
    return 0


def build_parser():
    ap = argparse.ArgumentParser(prog="jvortex", description="remeshed vortex particle method in JAX")
    sub = ap.add_subparsers(dest="command", required=True)
    sub.add_parser("cases", help="list the built-in cases")
    r = sub.add_parser("run", help="run a case or a run file, write HDF5 + XDMF + PNG")
    r.add_argument("target", nargs="?", default=None, help="a built-in case (jvortex cases) or a .toml run file")
    r.add_argument("--from", dest="from_", default=None, metavar="RESULTS.h5",
                   help="take the configuration from a run file written by jvortex run")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override an entry: steps, output.path, output.velocity, params.NAME or NAME")
    r.add_argument("--steps", type=int, default=None, help="number of steps (default: the case's)")
    r.add_argument("--out", default=None, help="run file (default: output.path, or runs/CASE.h5)")
    r.add_argument("--velocity", action="store_true", help="also store velocity snapshots")
    r.add_argument("--force", action="store_true", help="overwrite an existing run file")
    r.add_argument("--resume", action="store_true",
                   help="continue the run file from its last complete chunk (same configuration)")
    r.add_argument("--no-progress", action="store_true")
    r.add_argument("--json", action="store_true", help="print the run summary as JSON")
    p = sub.add_parser("plot", help="draw a snapshot of a run file with the bodies and the force history")
    p.add_argument("results")
    p.add_argument("--index", type=int, default=-1, help="snapshot index (default: the last)")
    p.add_argument("--out", default=None, help="PNG path (default: beside the run file)")
    a = sub.add_parser("animate", help="write a GIF/MP4 of a run file's vorticity with the bodies")
    a.add_argument("results")
    a.add_argument("--out", default=None, help=".gif or .mp4 (default: beside the run file, .gif)")
    a.add_argument("--fps", type=int, default=10)
    a.add_argument("--stride", type=int, default=1, help="every stride-th snapshot")
    a.add_argument("--start", type=int, default=0, help="the first snapshot (default 0)")
    rp = sub.add_parser("repair", help="make the file of a killed run readable by ParaView / plain HDF5")
    rp.add_argument("results")
    v = sub.add_parser("validate", help="compare a case with its published/analytic reference")
    v.add_argument("case")
    v.add_argument("--quick", action="store_true", help="smaller, faster variant")
    v.add_argument("--json", action="store_true")
    v.add_argument("--outdir", default="validation", help="where figures go (default ./validation)")
    b = sub.add_parser("bench", help="benchmarks")
    b.add_argument("name")
    b.add_argument("--quick", action="store_true")
    b.add_argument("--json", action="store_true")
    return ap


def main(argv=None) -> int:
    """The ``jvortex`` command: parse ``argv`` (default ``sys.argv[1:]``), run the subcommand, return the exit status.

    A ``ValueError`` (bad input: the message names the argument, its value and
    what is allowed) is printed as ``jvortex CMD: error: ...`` and gives 2.
    """
    args = build_parser().parse_args(argv)
    handler = {"cases": _cmd_cases, "run": _cmd_run, "validate": _cmd_validate, "bench": _cmd_bench, "plot": _cmd_plot,
               "animate": _cmd_animate, "repair": _cmd_repair}[args.command]
    try:
        return handler(args)
    except ValueError as e:
        print(f"jvortex {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
