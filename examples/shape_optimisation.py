r"""Shape optimisation with optax: the least-drag body of fixed area, at Re = 40 or Re = 100.

    python examples/shape_optimisation.py --quick          # tiny grid, 2 iterations (the test runs this)
    python examples/shape_optimisation.py --re 40          # the README figures (about 30 min on 2 cores)
    python examples/shape_optimisation.py --re 100         # shedding: mean drag over the last periods

The body is a :class:`jvortex.bodies.shapes.FourierStar` parameterised by
:class:`jvortex.workflows.optimize.FixedAreaStar`: its area is that of the circle of
diameter D = 1 for every parameter vector, and its radius stays positive
(bounded coefficients through tanh), so any optimiser step is admissible; the
bound is chosen from the grid so that the body also stays resolved
(:func:`jvortex.workflows.optimize.max_amplitude_for`). It starts from the circle. The
objective is the mean drag coefficient :math:`C_D = F_x/(\tfrac12\rho U^2 D)`
over the last part of an impulsive start (after the start transient at
Re 40, over shedding periods at Re 100), and its gradient is reverse mode
through every solver step with ``jax.checkpoint`` per saved segment.

The optimisation runs with a moderate penalization :math:`\lambda\Delta t`
(default 10): with the validated :math:`\lambda = 10^8` the rigid region is
the set of nodes where the mask is nonzero at all, and the drag is a nearly
piecewise constant function of the shape. The optimum is then verified by
forward runs with :math:`\lambda = 10^8` at the optimisation grid and at a
finer one (``--verify-factor``), in a larger box and over a longer time.

Prints each iteration's objective and gradient norm, the final coefficients
and the drag reduction against the circle; writes ``shape.png``,
``history.png``, ``vorticity.png``, ``drag-verify.png`` and ``results.json``
to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from jvortex.app.plotting import body_outlines, figure, save, vorticity_image
from jvortex.bodies.shapes import FourierStar
from jvortex.workflows import optimize as opt

# Sizes. "box" in diameters (x0, x1, y0, y1); "verify": the forward checks with the rigid body (lambda = 1e8).
SIZES = {
    "quick": dict(re=40.0, resolution=12, box=(-2.0, 4.0, -2.0, 2.0), t_end=3.0, average=1.0, n_saves=3, damping=8,
                  iterations=1, start_sheet=False, modes=3, n_samples=64, n_iter=2, lr=0.05, kick=0.0,
                  verify=dict(factor=1.5, box=(-2.0, 4.0, -2.0, 2.0), t_end=3.0, average=1.0, cfl=1.0, damping=8,
                              iterations=1, same_grid=False)),
    "re40": dict(re=40.0, resolution=16, box=(-2.0, 6.0, -2.0, 2.0), t_end=12.0, average=4.0, n_saves=16, damping=16,
                 iterations=2, start_sheet=False, modes=4, n_samples=256, n_iter=20, lr=0.05, kick=0.0,
                 verify=dict(factor=1.5, box=(-3.0, 10.0, -3.0, 3.0), t_end=30.0, average=10.0, cfl=0.5,
                             damping=16, iterations=2, same_grid=True)),
    "re100": dict(re=100.0, resolution=16, box=(-2.0, 8.0, -2.5, 2.5), t_end=50.0, average=18.0, n_saves=25,
                  damping=16, iterations=2, start_sheet=False, modes=4, n_samples=256, n_iter=10, lr=0.05, kick=0.2,
                  verify=dict(factor=1.5, box=(-3.0, 12.0, -4.0, 4.0), t_end=80.0, average=30.0, cfl=1.0,
                              damping=16, iterations=2, same_grid=True)),
}


def parse(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="tiny grid, few steps, 2 iterations (< 1 min)")
    ap.add_argument("--re", type=float, default=40.0, help="Reynolds number UD/nu: 40 (default) or 100 pick the "
                    "preset sizes; other values use the Re 40 sizes")
    ap.add_argument("--iterations", type=int, default=None, help="optimiser iterations (preset: 20 / 10 / 2)")
    ap.add_argument("--optimizer", choices=opt.OPTIMIZERS, default="adam")
    ap.add_argument("--lr", type=float, default=None, help="Adam learning rate (preset 0.05)")
    ap.add_argument("--resolution", type=float, default=None, help="grid points per diameter of the optimisation")
    ap.add_argument("--modes", type=int, default=None, help="Fourier modes 1..K (cosine modes: symmetric bodies)")
    ap.add_argument("--asymmetric", action="store_true", help="sine modes too (bodies not symmetric about y = 0)")
    ap.add_argument("--max-amplitude", type=float, default=None,
                    help="bound rho of sum_k |(a_k, b_k)| (default: the largest the grid resolves)")
    ap.add_argument("--lam-dt", type=float, default=10.0, help="lambda * dt of the optimisation (default 10)")
    ap.add_argument("--t-end", type=float, default=None, help="horizon of each optimisation run")
    ap.add_argument("--average", type=float, default=None, help="time units averaged at the end of each run")
    ap.add_argument("--verify-factor", type=float, default=None, help="refinement of the verification grid (1.5)")
    ap.add_argument("--no-verify", action="store_true", help="skip the forward verification runs")
    ap.add_argument("--fd-check", action="store_true",
                    help="compare the gradient with a central finite difference along it at the circle")
    ap.add_argument("--start", default=None, metavar="RESULTS_JSON",
                    help="start from the optimum z of an earlier run's results.json (with --iterations 0: re-verify "
                         "it); the sizes, --modes and --asymmetric must match that run")
    ap.add_argument("--out", default="shape_opt_out", help="output directory (default ./shape_opt_out)")
    args = ap.parse_args(argv)
    if args.iterations is not None and args.iterations < 0:
        ap.error(f"--iterations={args.iterations}: must be >= 0")
    for name in ("lr", "resolution", "lam_dt", "t_end", "average", "verify_factor"):
        v = getattr(args, name)
        if v is not None and not (math.isfinite(v) and v > 0):
            ap.error(f"--{name.replace('_', '-')}={v}: must be a finite number > 0")
    if args.modes is not None and args.modes < 1:
        ap.error(f"--modes={args.modes}: must be >= 1")
    if not (math.isfinite(args.re) and args.re > 0):
        ap.error(f"--re={args.re}: must be a finite number > 0")
    return args


def settings(args):
    key = "quick" if args.quick else ("re100" if args.re == 100 else "re40")
    s = dict(SIZES[key], verify=dict(SIZES[key]["verify"]))
    s["re"] = args.re if not args.quick else s["re"]
    for name, arg in (("n_iter", args.iterations), ("lr", args.lr), ("resolution", args.resolution),
                      ("modes", args.modes), ("t_end", args.t_end), ("average", args.average)):
        if arg is not None:
            s[name] = arg
    if args.verify_factor is not None:
        s["verify"]["factor"] = args.verify_factor
    s["size"] = key
    return s


def outline(shape, n=400):
    """Closed (x, y) of the smooth curve r(theta) of a FourierStar (for pictures)."""
    th = np.linspace(0, 2 * np.pi, n + 1)
    a, b = np.asarray(shape.a, float), np.asarray(shape.b, float)
    k = np.arange(1, a.size + 1)
    r = float(shape.r0) * (1 + a @ np.cos(np.outer(k, th)) + b @ np.sin(np.outer(k, th)))
    return r * np.cos(th), r * np.sin(th)


def main(argv=None):
    args = parse(argv)
    s = settings(args)
    os.makedirs(args.out, exist_ok=True)
    t_start = time.perf_counter()
    problem = opt.drag_problem(s["re"], s["resolution"], box=s["box"], t_end=s["t_end"], average=s["average"],
                               n_saves=s["n_saves"], damping=s["damping"], iterations=s["iterations"],
                               lam_dt=args.lam_dt, start_sheet=s["start_sheet"], kick=s["kick"])
    rho = args.max_amplitude if args.max_amplitude is not None else round(opt.max_amplitude_for(problem), 4)
    param = opt.FixedAreaStar(0.5, s["modes"], symmetric=not args.asymmetric, max_amplitude=rho,
                              n_samples=s["n_samples"])
    print(f"[{s['size']}] optimisation: {problem.describe()}")
    print(f"shape: FourierStar, {param.n_modes} modes ({'cos only' if param.symmetric else 'cos and sin'}), "
          f"area pi/4 (D = 1) fixed, sum_k |(a_k, b_k)| < rho = {rho:g}; optimizer {args.optimizer}"
          + (f" (lr {s['lr']:g})" if args.optimizer == "adam" else "") + f", {s['n_iter']} iterations")
    sys.stdout.flush()

    objective = opt.make_drag_objective(problem, param, checkpoint=True)
    vg = jax.jit(jax.value_and_grad(objective, has_aux=True))  # compiled once, used by the check and the loop
    fd = None
    if args.fd_check:
        fd = opt.directional_check(vg, param.zeros(), eps=0.02)
        print(f"gradient check at the circle, along the gradient: adjoint {fd['ad']:.5f}, central FD "
              f"(eps {fd['eps']}) {fd['fd']:.5f}, relative difference {fd['rel']:.2%}")

    def log(rec):
        flag = "  OVERFLOW" if rec["aux"]["overflow"] else ""
        if "linesearch_steps" in rec:
            flag += f"  (line search: {rec['linesearch_steps']} evaluations)"
        print(f"iter {rec['iteration']:3d}  C_D {rec['value']:.5f}  |grad| {rec['grad_norm']:.4e}  "
              f"{param.describe(rec['z'])}  ({rec['wall']:.1f} s){flag}")
        sys.stdout.flush()

    check = lambda i, z: opt.check_resolved(problem, param, z, iteration=i)  # noqa: E731
    optimizer = opt.make_optimizer(args.optimizer, s["lr"])
    z0 = param.zeros()
    if args.start:
        with open(args.start) as f:
            z0 = np.asarray(json.load(f)["z"], dtype=np.float32)
        if z0.shape != (param.n_params,):
            raise SystemExit(f"--start={args.start!r}: its z has {z0.size} entries, this run has {param.n_params} "
                             f"parameters (--modes {param.n_modes}, symmetric={param.symmetric})")
        print(f"start: {param.describe(z0)} (from {args.start})")
    try:
        records = opt.optimise(objective, jnp.asarray(z0), optimizer, s["n_iter"], check=check, callback=log,
                               value_and_grad=vg)
    except opt.ShapeError as e:
        print(f"STOP: {e}")
        raise SystemExit(2)
    t_opt = time.perf_counter() - t_start
    values = np.array([r["value"] for r in records])
    best = int(np.argmin(values))
    z_best = records[best]["z"]
    shape = param.shape(z_best)
    cd0 = values[0] if not args.start else float(vg(param.zeros())[0][0])  # the circle's objective
    print(f"optimisation: {len(records) - 1} iterations in {t_opt:.0f} s; best iterate {best}")
    print(f"final coefficients: {param.describe(z_best)}  (z = {np.round(z_best, 5).tolist()})")
    print(f"area {float(shape.area()):.6f} (circle {math.pi / 4:.6f}); points across {check(best, z_best):.1f}")
    print(f"objective (lambda dt = {args.lam_dt:g}, D/h = {problem.resolution:g}): circle C_D {cd0:.4f}, optimised "
          f"{values[best]:.4f}: drag reduction {100 * (1 - values[best] / cd0):.1f} %")
    sys.stdout.flush()

    results = {"size": s["size"], "re": s["re"], "optimisation": problem.describe(), "optimizer": args.optimizer,
               "lr": s["lr"], "max_amplitude": rho, "modes": param.n_modes, "symmetric": param.symmetric,
               "iterations": len(records) - 1, "best_iteration": best, "wall_time_optimisation_s": round(t_opt, 1),
               "objective": values.tolist(), "grad_norm": [r["grad_norm"] for r in records],
               "z": np.asarray(z_best).tolist(), "a": np.asarray(shape.a).tolist(), "b": np.asarray(shape.b).tolist(),
               "r0": float(shape.r0), "area": float(shape.area()), "reduction_objective_percent":
               100 * (1 - values[best] / cd0), "fd_check": fd}

    # --- pictures of the optimisation
    circle_shape = param.shape(param.zeros())
    fig, ax = figure(figsize=(6, 4))
    for r in records[1:-1]:
        ax.plot(*outline(param.shape(r["z"])), color="0.8", lw=0.6)
    ax.plot(*outline(circle_shape), "k--", lw=1.2, label="circle")
    ax.plot(*outline(shape), "C3", lw=2, label=f"optimised (iteration {best})")
    ax.set_aspect("equal")
    ax.set(xlabel="x / D", ylabel="y / D", title=f"Re {s['re']:g}: shapes of equal area (grey: iterates)")
    ax.legend(fontsize=8)
    paths = {"shape": save(fig, os.path.join(args.out, "shape.png"))}
    fig, axes = figure(1, 2, figsize=(10, 3.6))
    it = np.arange(len(records))
    axes[0].plot(it, values, "o-")
    axes[0].set(xlabel="iteration", ylabel="objective: mean C_D",
                title=f"Re {s['re']:g}, D/h = {problem.resolution:g}, lambda dt = {args.lam_dt:g}")
    axes[1].semilogy(it, [r["grad_norm"] for r in records], "o-", color="C1")
    axes[1].set(xlabel="iteration", ylabel="|dJ/dz|", title="gradient norm")
    paths["history"] = save(fig, os.path.join(args.out, "history.png"))

    # --- verification: forward runs with the rigid body (lambda = 1e8), at the optimisation grid and a finer one
    star = lambda sh: FourierStar(sh.r0, sh.a, sh.b, n_samples=max(sh.n_samples, 256))  # noqa: E731
    verify = {}
    if not args.no_verify:
        v = s["verify"]
        runs = [("optimisation grid, lambda 1e8", dict(resolution=s["resolution"], box=s["box"], t_end=s["t_end"],
                                                      average=s["average"], cfl=1.0, damping=s["damping"],
                                                      iterations=s["iterations"])),
                (f"{v['factor']:g}x finer, lambda 1e8", dict(resolution=v["factor"] * s["resolution"], box=v["box"],
                                                           t_end=v["t_end"], average=v["average"], cfl=v["cfl"],
                                                           damping=v["damping"], iterations=v["iterations"]))]
        if not v["same_grid"]:
            runs = runs[1:]
        for name, kw in runs:
            t0 = time.perf_counter()
            vp = opt.drag_problem(s["re"], kw["resolution"], box=kw["box"], t_end=kw["t_end"], average=kw["average"],
                                  cfl=kw["cfl"], damping=kw["damping"], iterations=kw["iterations"],
                                  start_sheet=True, kick=s["kick"], n_saves=10)
            drag = jax.jit(opt.make_drag_function(vp, checkpoint=False))
            out = {}
            for label, sh in (("circle", circle_shape), ("optimised", shape)):
                cd, aux = drag(star(sh))
                out[label] = {"C_D": float(cd), "cd": np.asarray(aux["cd"]), "cl": np.asarray(aux["cl"]),
                              "omega": np.asarray(aux["omega"]), "overflow": bool(aux["overflow"])}
            for o in out.values():  # half the peak-to-peak lift over the averaged window (shedding or not)
                o["C_L_amplitude"] = 0.5 * float(np.ptp(o["cl"][-vp.n_average:]))
            red = 100 * (1 - out["optimised"]["C_D"] / out["circle"]["C_D"])
            wall = time.perf_counter() - t0
            print(f"verify [{name}]: {vp.describe()}")
            print(f"verify [{name}]: circle C_D {out['circle']['C_D']:.4f}, optimised {out['optimised']['C_D']:.4f}: "
                  f"drag reduction {red:.1f} %; C_L amplitude {out['circle']['C_L_amplitude']:.3f} / "
                  f"{out['optimised']['C_L_amplitude']:.3f} ({wall:.0f} s)"
                  + ("  OVERFLOW" if out["circle"]["overflow"] or out["optimised"]["overflow"] else ""))
            sys.stdout.flush()
            verify[name] = {"problem": vp, "runs": out, "reduction_percent": red, "wall_s": round(wall, 1)}
        results["verification"] = {k: {"setup": v_["problem"].describe(), "C_D_circle": v_["runs"]["circle"]["C_D"],
                                       "C_D_optimised": v_["runs"]["optimised"]["C_D"],
                                       "C_L_amplitude_circle": v_["runs"]["circle"]["C_L_amplitude"],
                                       "C_L_amplitude_optimised": v_["runs"]["optimised"]["C_L_amplitude"],
                                       "reduction_percent": v_["reduction_percent"], "wall_s": v_["wall_s"]}
                                   for k, v_ in verify.items()}
        # drag histories and vorticity at the finest verification
        fig, ax = figure(figsize=(8, 3.8))
        for k, (name, v_) in enumerate(verify.items()):
            vp = v_["problem"]
            t = np.arange(vp.n_steps) * vp.dt
            for label, ls in (("circle", "--"), ("optimised", "-")):
                ax.plot(t[1:], v_["runs"][label]["cd"][1:], ls, color=f"C{k}", lw=1.2,
                        label=f"{label}, {name}: {v_['runs'][label]['C_D']:.3f}")
            ax.axvspan(t[-vp.n_average], t[-1], color=f"C{k}", alpha=0.06)
        cds = [v_["runs"][lab]["cd"][5:] for v_ in verify.values() for lab in ("circle", "optimised")]
        lo, hi = min(float(np.min(c)) for c in cds), max(float(np.percentile(c, 95)) for c in cds)
        ax.set(xlabel="t U / D", ylabel="C_D", ylim=(max(0.0, lo - 0.1), hi + 0.2),
               title=f"Re {s['re']:g}: verification (shaded: averaged windows)")
        ax.legend(fontsize=7)
        paths["drag_verify"] = save(fig, os.path.join(args.out, "drag-verify.png"))
        name, v_ = list(verify.items())[-1]
        vp = v_["problem"]
        fig, axes = figure(2, 1, figsize=(8, 6.5))
        fig.subplots_adjust(hspace=0.4)
        vmax = 5.0 if s["re"] < 300 else 20.0
        for ax, label, sh in zip(axes, ("circle", "optimised"), (circle_shape, shape)):
            im = vorticity_image(ax, vp.config.grid, v_["runs"][label]["omega"], vmax=vmax,
                                 title=f"{label}, Re {s['re']:g}, D/h = {vp.resolution:g}, t = {vp.t_end:g}: "
                                       f"mean C_D {v_['runs'][label]['C_D']:.3f}")
            body_outlines(ax, vp.config.grid, vp.params(star(sh)).bodies, 0.0)
            ax.set_xlim(max(vp.config.grid.lower[0], -1.5), min(vp.config.grid.upper[0], 6.0))
            ax.set_ylim(max(vp.config.grid.lower[1], -1.5), min(vp.config.grid.upper[1], 1.5))
            ax.set_aspect("equal")
        fig.colorbar(im, ax=list(axes), label="vorticity", shrink=0.8)
        paths["vorticity"] = save(fig, os.path.join(args.out, "vorticity.png"))
    results["wall_time_total_s"] = round(time.perf_counter() - t_start, 1)
    results["figures"] = paths
    with open(os.path.join(args.out, "results.json"), "w") as f:
        json.dump(results, f, indent=1)
    for k, p in paths.items():
        print(f"wrote {p}")
    print(f"total wall time {results['wall_time_total_s']:.0f} s")
    return results


if __name__ == "__main__":
    main()
