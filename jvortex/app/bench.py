"""Benchmarks: ``jvortex bench NAME [--quick] [--json]``.

``BENCHMARKS[name](quick) -> dict`` (JSON-serialisable). Every result has
``{"name", "rows": [...], "notes", "device", "repeats"}``. Times are medians
over ``repeats`` samples (5, quick 3) of jitted code after a warm-up call
(compilation excluded), each ended by ``jax.block_until_ready``; operations
that take less than ~20 ms are timed in batches and divided. Quantities that
are compared (ratios) are measured in the same run, interleaved sample by
sample, so that the load of a shared machine affects both alike.

``step-cost`` -- one full jvortex step (``make_step``, default ``Config``:
RK2, stencil remeshing, ``max_shift=2``; periodic 2-D, the decaying-turbulence
field, ``dt`` from ``stable_dt``) against one ``rfft2`` + ``irfft2`` pair on the
same grid, and the step inside a rollout (``make_simulate``), with the real FFTs
counted in the compiled programs (:func:`fft_counts`). Rows::

    {"n", "kernel", "fft_pair_ms", "step_ms", "ratio" (step / fft pair, goal <= 6),
     "ffts_step" (9), "rollout_step_ms", "rollout_ratio", "ffts_rollout_step" (7),
     "velocity_ms", "diffusion_ms", "remesh_ms", "interpolate_ms" (one call each;
     interpolate: both velocity components), "components_ms" (the step's calls:
     2 diffusions + 2 velocity solves + 2 remeshes + 1 interpolation)}

``remesh`` -- remeshing (and interpolation) cost per particle, 2-D periodic,
one particle per node displaced uniformly at random within one cell per axis,
stencil form (``max_shift=1``, the least that holds this displacement, and the
default 2) against the scatter form. Rows::

    {"n", "kernel", "method", "max_shift" (None for scatter), "remesh_ns_per_particle",
     "interpolate_ns_per_particle", "max_abs_diff_vs_scatter" (remeshed field),
     "scatter_over_stencil" (remesh time ratio, stencil rows only)}

``bodies`` -- a step with one body (fixed circle, oscillating circle, NACA
0024) against the same step without, on the cylinder case's unbounded grid.
Rows::

    {"resolution", "grid", "bodies", "penalization_iterations", "step_ms" (per step, in a 10-step scan),
     "overhead" (with / without - 1, goal <= 0.25)}

``vs-jaxcfd`` -- error against wall time to the same final time on the
decaying-turbulence case (:mod:`jvortex.app.cases.decaying_turbulence`): jvortex
(each kernel, several schemes / Lagrangian CFL numbers) and jax-cfd's
spectral CN-RK4 (its stable step at Courant 0.5 and 1.0 on the same grid, and
on coarser and finer grids), all from the same initial vorticity, errors
against the 2x-resolution jax-cfd reference truncated to the comparison grid.
Rows::

    {"solver", "n" (solver grid), "kernel", "scheme", "max_shift", "cfl", "dt", "steps",
     "rel_l2_error", "wall_s" (median), "compile_s", "overflow",
     "jaxcfd_wall_at_equal_error_s" (jax-cfd's error-wall frontier interpolated
     log-log at this error), "equal_error_basis" ("interpolated"; "bound" above
     the frontier's largest error: the cheapest jax-cfd run with a smaller
     error; "lower bound" below its smallest error: the costliest jax-cfd run,
     none of which reached this error),
     "speedup_at_equal_error" (that / wall_s; goal >= 2)}
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import platform
import re
import time
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from jvortex import solver
from jvortex.app.cases import decaying_turbulence as dturb
from jvortex.app.cases import taylor_green_3d as tg3d
from jvortex.app.interop import spectral_resample
from jvortex.core import split as split_lib
from jvortex.core.grid import Grid
from jvortex.core.operators import make_diffusion
from jvortex.core.poisson import make_velocity_solver
from jvortex.core.remesh import make_remesher

__all__ = ["BENCHMARKS"]

NU = 1e-3


def _device() -> str:
    d = jax.devices()[0]
    return f"{d.platform}:{d.device_kind} ({platform.processor() or platform.machine()}), jax {jax.__version__}"


def _repeats(quick: bool) -> int:
    return 3 if quick else 5


def _interleaved(fns: dict, repeats: int, min_sample_s: float = 0.02) -> dict:
    """Median seconds per call of each zero-argument function, sampled round-robin.

    Each function is called once (warm-up/compile), then batched so a sample
    lasts about ``min_sample_s``; the samples of all functions alternate.
    """
    batch = {}
    for k, f in fns.items():
        jax.block_until_ready(f())
        t0 = time.perf_counter()
        jax.block_until_ready(f())
        one = time.perf_counter() - t0
        batch[k] = max(1, int(math.ceil(min_sample_s / max(one, 1e-7))))
    samples = {k: [] for k in fns}
    for _ in range(repeats):
        for k, f in fns.items():
            t0 = time.perf_counter()
            for _ in range(batch[k]):
                out = f()
            jax.block_until_ready(out)
            samples[k].append((time.perf_counter() - t0) / batch[k])
    return {k: float(np.median(v)) for k, v in samples.items()}


def _grid(n):
    return Grid((n, n), 0.0, 2 * math.pi, "periodic")


# ----------------------------------------------------------------- step-cost
_FFT = re.compile(r"=\s*c(?:64|128)\[([0-9,]*)\][^ ]*\s+fft\(|=\s*f(?:32|64)\[([0-9,]*)\][^ ]*\s+fft\(")
_FFT_LEN = re.compile(r"fft_length=\{([0-9,]+)\}")
_COMP = re.compile(r"^(?:ENTRY )?%?([\w.-]+) .*\{$")
_CALLS = re.compile(r"(?:body|condition|to_apply|calls|true_computation|false_computation)=%?([\w.-]+)|"
                    r"branch_computations=\{([^}]*)\}")


def _hlo_ffts(text: str) -> dict:
    """``{computation: [scalar FFTs of each fft instruction ...]}`` and the call graph of compiled HLO text.

    A transform of a ``(b, n0, n1)`` array over its last two axes counts ``b`` scalar FFTs."""
    comps, calls, cur = {}, {}, None
    for line in text.splitlines():
        m = _COMP.match(line.strip()) if not line.startswith(" ") else None
        if m:
            cur = m.group(1)
            comps[cur], calls[cur] = [], set()
            continue
        if cur is None:
            continue
        if " fft(" in line:
            dims = next(g for g in _FFT.search(line).groups() if g is not None)
            shape = [int(d) for d in dims.split(",") if d]
            k = len(_FFT_LEN.search(line).group(1).split(","))
            comps[cur].append(int(np.prod(shape[:-k])) if len(shape) > k else 1)
        for a, b in _CALLS.findall(line):
            for name in ([a] if a else [x.strip().lstrip("%") for x in b.split(",")]):
                calls[cur].add(name)
    return {"ffts": comps, "calls": calls}


def _count_under(h: dict, root: str) -> int:
    seen, todo, total = set(), [root], 0
    while todo:
        c = todo.pop()
        if c in seen or c not in h["ffts"]:
            continue
        seen.add(c)
        total += sum(h["ffts"][c])
        todo.extend(h["calls"][c])
    return total


def fft_counts(n: int = 64, kernel: str = "m4p") -> dict:
    """Real FFTs (scalar transforms) of a 2-D periodic RK2 step, counted in the compiled programs:
    ``step`` (one jitted ``make_step``) and ``rollout_step`` (the loop body of ``make_simulate``)."""
    grid = _grid(n)
    cfg = solver.Config(grid, kernel=kernel)
    w = jnp.asarray(dturb.initial_vorticity(n), jnp.float32)
    state = solver.init_state(cfg, w)
    params = solver.make_params(NU, 0.01, dtype=jnp.float32)
    step_text = jax.jit(solver.make_step(cfg)).lower(state, params).compile().as_text()
    h = _hlo_ffts(step_text)
    entry = [c for c in h["ffts"] if c.startswith("main")] or list(h["ffts"])
    step = sum(_count_under(h, c) for c in entry[:1])
    roll_text = jax.jit(solver.make_simulate(cfg, 4, save_fields=False)).lower(state, params).compile().as_text()
    hr = _hlo_ffts(roll_text)
    bodies = set(re.findall(r"while\(.*body=%?([\w.-]+)", roll_text))
    per = max((_count_under(hr, b) for b in bodies), default=0)
    return {"n": n, "kernel": kernel, "step": step, "rollout_step": per}


#: steps of the rollout whose per-step cost ``step-cost`` reports beside the single step
ROLLOUT = 20


def _step_cost_3d(n: int, reps: int) -> dict:
    """One 3-D periodic step (default Config: split transport, M4', dealiased classical stretching) of the
    Taylor-Green vortex against one rfftn + irfftn pair of a scalar field, with its stages timed as separately
    jitted calls on the same grid."""
    grid, w = _taylor_green_3d(n)
    cfg = solver.Config(grid)
    nu = 1 / 1600
    dt = solver.stable_dt(cfg, w, nu)
    params = solver.make_params(nu, dt)
    state = solver.init_state(cfg, w)
    ops = solver.config.operators(cfg)
    stages = solver.stages.build(cfg, ops)
    fft = jax.jit(lambda x: jnp.fft.irfftn(jnp.fft.rfftn(x), s=x.shape))
    step = jax.jit(solver.make_step(cfg))
    transport = jax.jit(lambda s: stages["transport"](s, params, None).omega)
    diffusion = jax.jit(lambda s: stages["diffusion"](s, params, None)[0].omega)
    velocity = jax.jit(ops.solve)
    u = velocity(w)
    sweep = [(a, 0.5 * dt) for a in range(3)]
    advect = jax.jit(lambda q, u: split_lib.advect(ops.axis_remesher, grid, q, u, sweep)[0])
    predictor = jax.jit(ops.gradient_fd)
    t = _interleaved({"fft": lambda: fft(w[0]), "step": lambda: step(state, params),
                      "transport": lambda: transport(state), "diffusion": lambda: diffusion(state),
                      "velocity": lambda: velocity(w), "sweep": lambda: advect(w, u),
                      "predictor_gradient": lambda: predictor(w)}, reps)
    ms = {k: 1e3 * v for k, v in t.items()}
    return {"dim": "3d", "n": n, "kernel": cfg.kernel, "fft_pair_ms": ms["fft"], "step_ms": ms["step"],
            "ratio": ms["step"] / ms["fft"],
            "stages_over_fft": {"transport": ms["transport"] / ms["fft"], "diffusion (x2 a step)": ms["diffusion"] / ms["fft"],
                                "velocity": ms["velocity"] / ms["fft"],
                                "three 1-D passes (x2 a step)": ms["sweep"] / ms["fft"],
                                "predictor gradient": ms["predictor_gradient"] / ms["fft"]},
            "stages_ms": {k: v for k, v in ms.items() if k not in ("fft", "step")}}


def step_cost(quick: bool = False) -> dict:
    sizes = (128, 256) if quick else (256, 512, 1024)
    reps = _repeats(quick)
    rows = []
    for n in sizes:
        grid = _grid(n)
        w = jnp.asarray(dturb.initial_vorticity(n))
        fft = jax.jit(lambda x: jnp.fft.irfft2(jnp.fft.rfft2(x), s=x.shape))
        velocity = jax.jit(make_velocity_solver(grid))
        diffuse = jax.jit(make_diffusion(grid))
        u = velocity(w)
        for kernel in ("m4p", "lambda42"):
            cfg = solver.Config(grid, kernel=kernel)
            dt = solver.stable_dt(cfg, w, NU)
            params = solver.make_params(NU, dt)
            state = solver.init_state(cfg, w)
            step = jax.jit(solver.make_step(cfg))
            roll = jax.jit(solver.make_simulate(cfg, ROLLOUT, save_fields=False))
            rm = make_remesher(grid, kernel, cfg.remesh, cfg.max_shift)
            remesh, interp = jax.jit(rm.remesh), jax.jit(rm.interpolate)
            disp = dt * u
            nudt = jnp.asarray(NU * dt / 2, w.dtype)
            t = _interleaved({
                "fft": lambda: fft(w), "step": lambda: step(state, params), "rollout": lambda: roll(state, params),
                "velocity": lambda: velocity(w), "diffusion": lambda: diffuse(w, nudt),
                "remesh": lambda: remesh(w, disp), "interpolate": lambda: interp(u, disp),
            }, reps)
            ms = {k: 1e3 * v for k, v in t.items()}
            counts = fft_counts(n, kernel)
            rows.append({
                "n": n, "kernel": kernel, "fft_pair_ms": ms["fft"], "step_ms": ms["step"],
                "ratio": ms["step"] / ms["fft"], "ffts_step": counts["step"],
                "rollout_step_ms": ms["rollout"] / ROLLOUT, "rollout_ratio": ms["rollout"] / ROLLOUT / ms["fft"],
                "ffts_rollout_step": counts["rollout_step"],
                "velocity_ms": ms["velocity"], "diffusion_ms": ms["diffusion"],
                "remesh_ms": ms["remesh"], "interpolate_ms": ms["interpolate"],
                "components_ms": 2 * ms["diffusion"] + 2 * ms["velocity"] + 2 * ms["remesh"] + ms["interpolate"],
            })
    for n in ((32,) if quick else (64, 128)):
        rows.append(_step_cost_3d(n, reps))
    return {
        "name": "step-cost", "device": _device(), "repeats": reps, "rows": rows,
        "notes": ("One jitted make_step (default Config: RK2, stencil, max_shift=2) / one jitted rfft2+irfft2 "
                  "pair, same grid, interleaved samples; goal ratio <= 6. rollout_*: per step of a jitted "
                  f"{ROLLOUT}-step make_simulate (one diagnostics evaluation at its end included), which keeps the "
                  "vorticity's transform between steps; ffts_*: scalar real FFTs counted in the compiled programs "
                  "(step: 9; in a rollout: 7). Components are separately jitted calls "
                  "(float32): an RK2 step makes 2 diffusions (2 FFT pairs), 2 velocity solves (1 rfft + 2 irfft "
                  "each), 2 remeshes and 1 two-component interpolation, so ~5 FFT pairs are spent in "
                  "the spectral parts alone. Rows with dim '3d': the Taylor-Green vortex at Re 1600 on a periodic "
                  "n^3 grid, default 3-D Config (dimension-split transport X/2 Y/2 Z/2 S Z/2 Y/2 X/2, M4', "
                  "dealiased classical stretching), one make_step / one rfftn + irfftn of a scalar field (goal "
                  "<= 15); stages_over_fft: separately jitted stages (the transport stage holds two "
                  "velocity+stretching evaluations, the predictor's gradient and two sweeps of three 1-D passes "
                  "of three components)."),
    }


# ----------------------------------------------------------------- remesh
def _remesh_cost_3d(n: int, reps: int) -> list:
    """3-D periodic remesh of a three-component field, one particle per node, displacement uniform in (-h, h) per
    axis: the tensor-product stencil (``width^3`` shifted products) against three 1-D passes of the
    dimension-split transport (``3 width``), ns per particle (per node, all three components)."""
    from jvortex.core.split import make_axis_remesher

    grid = Grid((n, n, n), 0.0, 2 * math.pi, "periodic")
    k1, k2 = jax.random.split(jax.random.PRNGKey(n))
    cells = jax.random.uniform(k1, (3, n, n, n), jnp.float32, -1.0, 1.0)
    q = jax.random.normal(k2, (3, n, n, n), jnp.float32)
    rows = []
    for kernel in ("m4p", "lambda42"):
        tensor = jax.jit(make_remesher(grid, kernel, "stencil", 2).remesh)
        arm = make_axis_remesher(grid, kernel, 2)
        sweep = [(a, grid.h) for a in range(3)]  # advect moves by tau * u / h cells: u = cells
        passes = jax.jit(lambda q, c: split_lib.advect(arm, grid, q, c, sweep, midpoint=False)[0])
        t = _interleaved({"tensor": lambda: tensor(q, cells * grid.h), "split": lambda: passes(q, cells)}, reps)
        rows.append({"dim": "3d", "n": n, "kernel": kernel, "method": "tensor stencil vs split",
                     "tensor_ns_per_particle": 1e9 * t["tensor"] / n**3, "split_ns_per_particle": 1e9 * t["split"] / n**3,
                     "split_speedup": t["tensor"] / t["split"]})
    return rows


def remesh_cost(quick: bool = False) -> dict:
    sizes = (128,) if quick else (256, 512)
    kernels = ("linear", "m4p", "lambda42", "lambda64")
    reps = _repeats(quick)
    rows = []
    for n in sizes:
        grid = _grid(n)
        key = jax.random.PRNGKey(n)
        k1, k2 = jax.random.split(key)
        disp = jax.random.uniform(k1, (2, n, n), jnp.float32, -1.0, 1.0) * grid.h
        q = jax.random.normal(k2, (n, n), jnp.float32)
        f = jax.random.normal(k2, (2, n, n), jnp.float32)
        for kernel in kernels:
            variants = {"scatter": make_remesher(grid, kernel, "scatter")}
            for ms in (1, 2):
                variants[f"stencil{ms}"] = make_remesher(grid, kernel, "stencil", ms)
            fns, outs = {}, {}
            for name, rm in variants.items():
                r, i = jax.jit(rm.remesh), jax.jit(rm.interpolate)
                outs[name] = np.asarray(r(q, disp))
                fns[name + ":remesh"] = (lambda r=r: r(q, disp))
                fns[name + ":interp"] = (lambda i=i: i(f, disp))
            t = _interleaved(fns, reps)
            npart = n * n
            for name in variants:
                stencil = name.startswith("stencil")
                row = {"n": n, "kernel": kernel, "method": "stencil" if stencil else "scatter",
                       "max_shift": int(name[-1]) if stencil else None,
                       "remesh_ns_per_particle": 1e9 * t[name + ":remesh"] / npart,
                       "interpolate_ns_per_particle": 1e9 * t[name + ":interp"] / npart / 2,
                       "max_abs_diff_vs_scatter": float(np.max(np.abs(outs[name] - outs["scatter"])))}
                if stencil:
                    row["scatter_over_stencil"] = t["scatter:remesh"] / t[name + ":remesh"]
                rows.append(row)
    for n in ((24,) if quick else (48, 64)):
        rows.extend(_remesh_cost_3d(n, reps))
    return {
        "name": "remesh", "device": _device(), "repeats": reps, "rows": rows,
        "notes": ("2-D periodic, float32, one particle per node, displacement uniform in (-h, h) per axis. "
                  "interpolate_ns_per_particle is per particle and per field component (2 components "
                  "interpolated per call). Stencil cost grows with (2*(half_support - 1 + max_shift) + 1)^2 "
                  "per particle; scatter with support^2. Rows with dim '3d': a three-component field on a periodic "
                  "n^3 grid, the tensor stencil (max_shift 2) against three chained 1-D passes (jvortex.core.split; "
                  "split_speedup = tensor / split), ns per node for all three components."),
    }


# ----------------------------------------------------------------- split
def _taylor_green_3d(n):
    g = Grid((n, n, n), 0.0, 2 * math.pi, "periodic")
    return g, jnp.asarray(tg3d.initial_vorticity(g), jnp.float32)


def split_cost(quick: bool = False) -> dict:
    """Dimension-split against tensor-product transport: one remesh (ns per particle) and one whole step (ms and
    per fft pair), 2-D and 3-D, periodic, float32, interleaved samples in one run."""
    cases = ([("2d", 128), ("3d", 32)] if quick else [("2d", 256), ("2d", 512), ("3d", 48), ("3d", 64)])
    reps = _repeats(quick)
    rows = []
    for dim, n in cases:
        if dim == "2d":
            grid = _grid(n)
            w = jnp.asarray(dturb.initial_vorticity(n))
            nu = NU
            fft = jax.jit(lambda x: jnp.fft.irfft2(jnp.fft.rfft2(x), s=x.shape))
        else:
            grid, w = _taylor_green_3d(n)
            nu = 1 / 1600
            fft = jax.jit(lambda x: jnp.fft.irfftn(jnp.fft.rfftn(x), s=x.shape))
        scalar = w if dim == "2d" else w[0]
        for kernel in ("m4p", "lambda42"):
            tensor = solver.Config(grid, kernel=kernel)
            dt = solver.stable_dt(tensor, w, nu)
            params = solver.make_params(nu, dt, ndim=grid.ndim)
            fns = {"fft": lambda: fft(scalar)}
            for adv in ("tensor", "split"):
                cfg = dataclasses.replace(tensor, advection=adv)
                step = jax.jit(solver.make_step(cfg))
                state = solver.init_state(cfg, w)
                fns[adv + ":step"] = lambda step=step, state=state: step(state, params)
            ops = solver.config.operators(tensor)
            u = ops.solve(w)
            disp = dt * u
            rm = jax.jit(ops.remesher.remesh)
            arm = ops.axis_remesher
            cells = disp / grid.h
            sweep = [(a, grid.h) for a in range(grid.ndim)]  # as the step runs them: one branch per pass
            split_remesh = jax.jit(lambda q, c, sweep=sweep, arm=arm, grid=grid:
                                   split_lib.advect(arm, grid, q, c, sweep, midpoint=False)[0])
            fns["tensor:remesh"] = lambda: rm(w, disp)
            fns["split:remesh"] = lambda: split_remesh(w, cells)
            t = _interleaved(fns, reps)
            npart = math.prod(grid.shape)
            rows.append({
                "dim": dim, "n": n, "kernel": kernel, "dt": float(dt), "fft_pair_ms": 1e3 * t["fft"],
                "tensor_step_ms": 1e3 * t["tensor:step"], "split_step_ms": 1e3 * t["split:step"],
                "tensor_step_over_fft": t["tensor:step"] / t["fft"], "split_step_over_fft": t["split:step"] / t["fft"],
                "step_speedup": t["tensor:step"] / t["split:step"],
                "tensor_remesh_ns_per_particle": 1e9 * t["tensor:remesh"] / npart,
                "split_remesh_ns_per_particle": 1e9 * t["split:remesh"] / npart,
                "remesh_speedup": t["tensor:remesh"] / t["split:remesh"],
            })
    return {
        "name": "split", "device": _device(), "repeats": reps, "rows": rows,
        "notes": ("Default Config (RK2, stencil, max_shift 2) with advection='tensor' against advection='split', same "
                  "grid, same stable dt (Lagrangian CFL 0.5), one jitted make_step each; remesh: one tensor remesh of "
                  "the vorticity against d successive 1-D remeshes of it with the same displacement. 2-D: the decaying "
                  "turbulence field of step-cost; 3-D: the Taylor-Green vortex (3 components). fft_pair: one "
                  "rfftn + irfftn of a scalar field on the grid."),
    }


# ----------------------------------------------------------------- vs-jaxcfd
def _frontier(curve):
    """The (error, wall) points no other point beats in both (sorted by error)."""
    pts = sorted((e, w) for e, w in curve if e > 0 and math.isfinite(e))
    front = []
    for e, w in pts:
        if not front or w < front[-1][1]:
            front.append((e, w))
    return front


def _equal_error_wall(curve, err):
    """jax-cfd's wall time at error ``err`` and how it was found.

    Inside the range of jax-cfd's error-wall frontier: log-log interpolation
    (``"interpolated"``). Above it: the cheapest jax-cfd run with an error
    <= ``err`` (``"bound"``: an upper bound on jax-cfd's cost, so the speed-up
    is a bound in jvortex's favour). Below it: the wall of the costliest jax-cfd
    run, none of which reached ``err`` (``"lower bound"``: reaching it takes a
    finer, costlier run, so the speed-up is a bound in jax-cfd's favour).
    ``(None, None)`` without a finite jax-cfd error.
    """
    pts = _frontier(curve)
    if not pts:
        return None, None
    if err < pts[0][0]:
        return max(w for e, w in curve if math.isfinite(e)), "lower bound"
    if err >= pts[-1][0]:
        return pts[-1][1], ("interpolated" if err == pts[-1][0] else "bound")
    for (e0, w0), (e1, w1) in zip(pts, pts[1:]):
        if e0 <= err <= e1:
            s = (math.log(err) - math.log(e0)) / (math.log(e1) - math.log(e0))
            return math.exp(math.log(w0) + s * (math.log(w1) - math.log(w0))), "interpolated"
    return None, None


def vs_jaxcfd(quick: bool = False) -> dict:
    reps = _repeats(quick)
    if quick:
        n, ref_n, t_end = 64, 128, 0.1
        cfd_runs = [(48, 1.0), (64, 0.5), (64, 1.0), (96, 1.0)]
        jv_runs = [(k, "rk2", 2, 0.5) for k in ("m4p", "lambda42", "lambda64")] + [("lambda42", "rk4", 6, 0.5)]
    else:
        n, ref_n, t_end = 256, 512, 0.5
        cfd_runs = [(192, 1.0), (256, 0.5), (256, 1.0), (320, 1.0), (384, 1.0)]
        jv_runs = [("m4p", "rk2", 2, 0.5), ("m4p", "rk4", 6, 0.5)]
        for k in ("lambda42", "lambda64"):
            jv_runs += [(k, "rk2", 2, 0.5), (k, "rk2", 4, 0.25), (k, "rk4", 6, 0.5), (k, "rk4", 6, 0.3)]
    w0, ref, ref_info = dturb.reference(n, ref_n, NU, t_end)
    programs = []
    for m, courant in cfd_runs:
        w_m = w0 if m == n else spectral_resample(w0, (m, m)).astype(np.float32)
        programs.append(dturb.jaxcfd_program(w_m, NU, t_end, dturb.jaxcfd_dt(m, NU, courant=courant),
                                             courant=courant))
    for kernel, scheme, ms, cfl in jv_runs:
        programs.append(dturb.jvortex_program(w0, NU, t_end, kernel=kernel, scheme=scheme, max_shift=ms, cfl=cfl))
    results = dturb.run_programs(programs, reps)
    rows, curve = [], []
    for out, info in results[:len(cfd_runs)]:
        out = out if info["n"] == n else spectral_resample(out, (n, n))
        e = dturb.rel_l2(out, ref) if info["finite"] else math.inf
        curve.append((e, info["wall_s"]))
        rows.append({"solver": "jax-cfd", "n": info["n"], "kernel": None, "scheme": "CN-RK4", "max_shift": None,
                     "cfl": info["courant"], "dt": info["dt"], "steps": info["n_steps"], "rel_l2_error": e,
                     "wall_s": info["wall_s"], "compile_s": info["compile_s"], "overflow": None})
    for out, info in results[len(cfd_runs):]:
        e = dturb.rel_l2(out, ref) if info["finite"] else math.inf
        eq, basis = _equal_error_wall(curve, e)
        rows.append({"solver": "jvortex", "n": n, "kernel": info["kernel"], "scheme": info["scheme"],
                     "max_shift": info["max_shift"], "cfl": info["cfl"], "dt": info["dt"], "steps": info["n_steps"],
                     "rel_l2_error": e, "wall_s": info["wall_s"], "compile_s": info["compile_s"],
                     "overflow": info["overflow"], "jaxcfd_wall_at_equal_error_s": eq, "equal_error_basis": basis,
                     "speedup_at_equal_error": None if eq is None else eq / info["wall_s"]})
    for r in rows:
        if r["solver"] == "jax-cfd":
            eq, basis = _equal_error_wall(curve, r["rel_l2_error"])
            r["jaxcfd_wall_at_equal_error_s"], r["equal_error_basis"] = eq, basis
            r["speedup_at_equal_error"] = None if eq is None else eq / r["wall_s"]
    return {
        "name": "vs-jaxcfd", "device": _device(), "repeats": reps, "rows": rows,
        "reference": {"n": ref_n, "dt": ref_info["dt"], "steps": ref_info["n_steps"], "t_end": t_end},
        "notes": (f"Decaying turbulence, nu={NU:g}, t={t_end:g}, errors at {n}^2 against jax-cfd {ref_n}^2 (from "
                  f"the spectrally upsampled {n}^2 field). jax-cfd rows on other grids start from the spectrally "
                  f"resampled field and are truncated to {n}^2; cfl is their advective Courant number. jvortex "
                  "rows: stencil remeshing, dt = min(Lagrangian CFL limit, stencil limit) rounded to land on "
                  "t_end. Wall times: median of repeats, compile excluded, float32; the repeats of all runs are "
                  "interleaved (round-robin) so that the machine's load affects them alike. Equal-error speed-up: "
                  "jax-cfd's (error, wall) frontier (runs not beaten in both) interpolated log-log "
                  "(basis 'interpolated'); above its largest error, the cheapest jax-cfd run with a smaller "
                  "error (basis 'bound': jax-cfd could be cheaper still, so the speed-up is an upper bound); "
                  "None below its smallest error. jax-cfd's own stable step is Courant 0.5; Courant 1.0 is "
                  "also stable here and gives the same error in half the steps, so the other grids use it."),
    }


# ----------------------------------------------------------------- bodies
def bodies_overhead(quick: bool = False) -> dict:
    """Cost of penalization, level sets and forces: a step with bodies against the same step without."""
    from jvortex.app.cases import cylinder
    from jvortex.bodies.motions import Body, Fixed, Oscillating
    from jvortex.bodies.shapes import NACA, Circle

    reps = _repeats(quick)
    rows = []
    for res in ((32,) if quick else (64, 128)):
        p = dict(cylinder.DEFAULTS, resolution=res)
        s = cylinder.setup(p)
        cfg, grid = s.config, s.config.grid
        rng = np.random.default_rng(0)
        w = jnp.asarray(rng.normal(size=grid.shape), s.state.omega.dtype)
        bare = solver.make_params(s.params.nu, s.params.dt, s.params.u_inf)
        variants = {
            "none": (),
            "fixed circle": (Body(Circle(jnp.asarray(0.5)), Fixed(jnp.zeros(2))),),
            "oscillating circle": (Body(Circle(jnp.asarray(0.5)),
                                        Oscillating(jnp.zeros(2), jnp.array([0.0, 0.2]), jnp.asarray(0.2))),),
            "fixed NACA 0024, chord 2 (400-point polygon)": (Body(NACA.from_digits("0024", chord=2.0),
                                                                  Fixed(jnp.array([-0.8, 0.0]), 0.1)),),
        }
        k = 10
        fns, args = {}, {}
        for iters in (1, 2):
            c = dataclasses.replace(cfg, penalization_iterations=iters)
            run = jax.jit(solver.make_simulate(c, k, k, save_fields=False))
            for name, bodies in variants.items():
                if iters == 2 and not bodies:
                    continue
                prm = solver.make_params(bare.nu, bare.dt, bare.u_inf, bodies=bodies)
                st = solver.init_state(cfg, w, bodies=bodies)
                args[(name, iters)] = (st, prm)
                fns[(name, iters)] = (lambda r=run, a=args[(name, iters)]: r(*a)[0].omega)
        t = _interleaved(fns, reps)
        for (name, iters), v in t.items():
            rows.append({"resolution": res, "grid": list(grid.shape), "bodies": name,
                         "penalization_iterations": iters if name != "none" else 0, "step_ms": 1e3 * v / k,
                         "overhead": v / t[("none", 1)] - 1})
    return {
        "name": "bodies", "device": _device(), "repeats": reps, "rows": rows,
        "notes": ("Steps inside one jitted make_simulate of 10 steps (lax.scan, as runs use it) on the cylinder "
                  "case's unbounded grid (RK2, M4', stencil), with and without bodies, interleaved samples; "
                  "'overhead' = step with bodies / step without - 1 (goal <= 0.25). A penalization update costs "
                  "one velocity solve (it needs u before the RK stages), the level set, the penalized velocity, "
                  "a finite-difference curl and the force sums; a fixed body's level set does not depend on t, "
                  "so XLA computes it once per call, not per step."),
    }


def coupling_overhead(quick: bool = False) -> dict:
    """Cost of two-way coupling: the DKT case's step with free discs against the same bodies held fixed."""
    from jvortex.app.cases import dkt
    from jvortex.app.runner import run_setup
    from jvortex.bodies.motions import Body, Fixed, is_free

    reps = _repeats(quick)
    p = dkt.CASE.params({"resolution": 16})
    s = dkt.setup(p)
    cfg, grid = s.config, s.config.grid
    rng = np.random.default_rng(0)
    w = jnp.asarray(rng.normal(size=grid.shape), s.state.omega.dtype)
    free = tuple(s.params.bodies)
    fixed = tuple(Body(b.shape, Fixed(b.motion.position)) if is_free(b) else b for b in free)
    k = 10
    run = jax.jit(solver.make_simulate(cfg, k, k, save_fields=False))
    fns = {}
    for name, bodies in (("fixed", fixed), ("free", free)):
        prm = dataclasses.replace(s.params, bodies=bodies)
        st = solver.init_state(cfg, w, bodies=bodies)
        fns[name] = (lambda a=(st, prm): run(*a)[0].omega)
    t = _interleaved(fns, reps)
    out = {"name": "coupling", "device": _device(), "repeats": reps, "grid": list(grid.shape),
           "step_ms_fixed": 1e3 * t["fixed"] / k, "step_ms_free": 1e3 * t["free"] / k,
           "overhead": t["free"] / t["fixed"] - 1}
    if not quick:  # the whole DKT case, as `jvortex validate dkt` runs it
        s = dkt.setup(p)
        _, hist = run_setup(s, progress=False)
        out.update({"dkt_steps": s.n_steps, "dkt_wall_s": hist["wall_time"]})
    out["notes"] = ("Steps inside one jitted make_simulate of 10 steps on the DKT grid (container + two discs, d/h = 16), "
                    "interleaved samples; 'free' adds the projection, gravity, the level-set collision forces of every "
                    "pair and the pose update to the same penalization; 'overhead' = free / fixed - 1 (goal <= 0.40).")
    return out


def ensemble(quick: bool = False) -> dict:
    """An ensemble as one call (:mod:`jvortex.workflows.ensemble`) against a Python loop of single runs.

    B members (16 at 128^2; quick: 4 at 64^2) of a fixed cylinder in a unit
    stream on the unbounded box [-2, 2]^2 (default Config: RK2, M4', stencil),
    each with its own Reynolds number (100 to 1000) and radius (0.4 to 0.55),
    10 steps of dt = h/2 in one ``make_simulate``. Variants, interleaved, in
    one process whose host is split into D = ``os.cpu_count()`` (at least 2)
    CPU devices (``jax_num_cpu_devices``; the measurement runs in a fresh
    subprocess so that the flag can be set before JAX starts):

    * ``loop``: each member's jitted run on device 0, dispatched in turn;
    * ``vmap``: ``make_ensemble`` on device 0, one vmap of all members;
    * ``batch_size=k``: ``make_ensemble(batch_size=k)``, ``lax.map`` over chunks of k members;
    * ``mesh`` / ``mesh, batch_size=k``: the same with ``mesh=`` over the D
      devices (``jax.shard_map``), i.e. all the host's cores.

    Rows::

        {"variant", "batch_size", "devices", "n", "members", "steps", "call_s" (median, all members),
         "member_step_ms", "speedup_vs_loop" (loop / this, goal >= 1.5), "max_abs_diff_vs_loop" (final vorticity),
         "temp_mb" (XLA's temporary buffers of the compiled call; loop: one member's)}
    """
    import json as _json
    import os
    import subprocess
    import sys

    n_dev = max(2, os.cpu_count() or 1)
    code = ("import jax, json; jax.config.update('jax_num_cpu_devices', %d); from jvortex import bench; "
            "print('JVORTEX-RESULT ' + json.dumps(bench._ensemble_measure(%r), default=float))" % (n_dev, bool(quick)))
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    env.pop("XLA_FLAGS", None)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("JVORTEX-RESULT ")]
    if proc.returncode or not line:
        raise RuntimeError(f"bench ensemble: the measuring subprocess failed (exit {proc.returncode}):\n"
                           f"{proc.stderr[-4000:]}")
    return _json.loads(line[-1][len("JVORTEX-RESULT "):])


def _ensemble_measure(quick: bool) -> dict:
    """The measurement of :func:`ensemble`, in a process with several CPU devices."""
    from jvortex.bodies.motions import Body, Fixed
    from jvortex.bodies.shapes import Circle
    from jvortex.workflows import ensemble as ens

    reps = _repeats(quick)
    devices = jax.devices()
    n_dev = len(devices)
    n, b, chunks = (64, 4, (1,)) if quick else (128, 16, (1, 2, 4))
    b = n_dev * math.ceil(b / n_dev)
    k = 10
    grid = Grid((n, n), (-2.0, -2.0), (2.0, 2.0), "unbounded")
    cfg = solver.Config(grid)
    dt = 0.5 * grid.h
    plist = [solver.make_params(1.0 / re, dt, (1.0, 0.0), lam=1e8,
                                bodies=(Body(Circle(jnp.asarray(r)), Fixed(jnp.zeros(2))),))
             for re, r in zip(np.geomspace(100.0, 1000.0, b), np.linspace(0.4, 0.55, b))]
    x, y = grid.mesh()
    w0 = jnp.asarray(np.exp(-((x - 1.0) ** 2 + y**2) / 0.05), jnp.float32)  # a vortex blob behind the body
    slist = [solver.init_state(cfg, w0, bodies=p.bodies) for p in plist]
    S, P = ens.stack_states(slist), ens.stack_params(plist)
    single = jax.jit(solver.make_simulate(cfg, k, k, save_fields=False))
    mesh = jax.make_mesh((n_dev,), ("members",))
    runs = {("vmap", None, 1): ens.make_ensemble(cfg, k, k, save_fields=False)}
    runs.update({(f"batch_size={c}", c, 1): ens.make_ensemble(cfg, k, k, save_fields=False, batch_size=c)
                 for c in chunks})
    runs[("mesh", None, n_dev)] = ens.make_ensemble(cfg, k, k, save_fields=False, mesh=mesh)
    runs.update({(f"mesh, batch_size={c}", c, n_dev): ens.make_ensemble(cfg, k, k, save_fields=False, mesh=mesh,
                                                                      batch_size=c) for c in chunks})
    fns = {("loop", None, 1): lambda: [single(s, p)[0].omega for s, p in zip(slist, plist)]}
    fns.update({key: (lambda r=r: r(S, P)[0].omega) for key, r in runs.items()})
    ref = np.stack([np.asarray(o) for o in fns[("loop", None, 1)]()])
    temp = {("loop", None, 1): single.lower(slist[0], plist[0]).compile().memory_analysis()}
    temp.update({key: r.lower(S, P).compile().memory_analysis() for key, r in runs.items()})
    t = _interleaved(fns, reps)
    rows = []
    for key, v in t.items():
        m = temp[key]
        rows.append({"variant": key[0], "batch_size": key[1], "devices": key[2], "n": n, "members": b, "steps": k,
                     "call_s": v, "member_step_ms": 1e3 * v / (b * k), "speedup_vs_loop": t[("loop", None, 1)] / v,
                     "max_abs_diff_vs_loop": float(np.max(np.abs(np.asarray(fns[key]()) - ref))),
                     "temp_mb": None if m is None else m.temp_size_in_bytes / 2**20})
    return {
        "name": "ensemble", "device": _device(), "repeats": reps, "rows": rows,
        "notes": (f"{b} members, {n}^2 unbounded grid, fixed cylinder (radius 0.4..0.55, Re 100..1000, lambda 1e8), "
                  f"{k} steps per call, float32, interleaved samples, median, one process with the host split into "
                  f"{n_dev} CPU devices (jax_num_cpu_devices). loop = a Python loop over the members' jitted single "
                  "runs (device 0); vmap = jvortex.workflows.ensemble.make_ensemble (one vmap, device 0); batch_size=k = "
                  "lax.map over chunks of k vmapped members; mesh = the same call with mesh= over all the CPU "
                  "devices (jax.shard_map). Goal: >= 1.5x the loop on 2 CPU cores. temp_mb: XLA's temporary "
                  "buffers of the compiled call."),
    }


# ----------------------------------------------------------------- gradients through long rollouts
GRAD_BUDGET_BYTES = 2 * 2**30


def _grad_case(resolution: int):
    """The Re 100 cylinder wake (:mod:`jvortex.app.cases.cylinder_wake`) on the box [-3, 5] x [-4, 4]: 256^2 at D/32."""
    from jvortex.app.cases import cylinder_wake

    p = cylinder_wake.CASE.params({"resolution": resolution, "x0": -3.0, "x1": 5.0, "y0": -4.0, "y1": 4.0,
                                   "t_end": 1.0, "n_saves": 1})
    return cylinder_wake.setup(p)


def _drag_objective(s, n_steps: int, checkpoint, window: int = 50):
    """``J(radius)``: the mean drag coefficient over the last ``window`` steps of ``n_steps``."""
    from jvortex.bodies.shapes import Circle
    from jvortex.workflows.rollout import mean_force_coefficients

    run = solver.make_simulate(s.config, n_steps, save_fields=False, checkpoint=checkpoint)
    body = s.params.bodies[0]

    def J(radius):
        prm = dataclasses.replace(s.params, bodies=(dataclasses.replace(body, shape=Circle(radius)),))
        return mean_force_coefficients(run(s.state, prm)[1], 0, min(window, n_steps))[0]

    return J


def _memory(compiled) -> dict:
    m = compiled.memory_analysis()
    if m is None:
        return {}
    mib = {k: getattr(m, f"{k}_size_in_bytes") / 2**20 for k in ("temp", "argument", "output", "generated_code")}
    mib["total"] = mib["temp"] + mib["argument"] + mib["output"]
    return {f"{k}_mib": v for k, v in mib.items()}


def _rss_probe(resolution: int, n_steps: int, checkpoint) -> None:
    """Subprocess body of ``grad-memory``: prints the RSS before and the peak after one value_and_grad call."""
    import json
    import resource

    s = _grad_case(resolution)
    r0 = jnp.asarray(0.5, s.state.omega.dtype)
    f = jax.jit(jax.value_and_grad(_drag_objective(s, n_steps, checkpoint))).lower(r0).compile()

    def status(key):
        with open("/proc/self/status") as fh:
            return next(int(line.split()[1]) * 1024 for line in fh if line.startswith(key + ":"))

    before, hwm_before = status("VmRSS"), status("VmHWM")
    v, g = jax.block_until_ready(f(r0))
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    print(json.dumps({"rss_before_mib": before / 2**20, "hwm_before_run_mib": hwm_before / 2**20,
                      "peak_rss_mib": peak / 2**20, "finite": bool(np.isfinite(float(g)))}))


def _rss(resolution: int, n_steps: int, checkpoint) -> dict:
    import json
    import os
    import subprocess
    import sys

    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    env = dict(os.environ, PYTHONPATH=root + os.pathsep + os.environ.get("PYTHONPATH", ""))
    code = f"from jvortex.app.bench import _rss_probe; _rss_probe({resolution}, {n_steps}, {checkpoint!r})"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    r = json.loads(out.stdout.strip().splitlines()[-1])
    r["run_increment_mib"] = max(0.0, r["peak_rss_mib"] - r["rss_before_mib"])
    return r


def grad_memory(quick: bool = False) -> dict:
    r"""Peak memory of the gradient of a long rollout, with and without checkpointing.

    The Re 100 cylinder wake on [-3, 5] x [-4, 4] (256^2 at D/32; quick: 128^2
    at D/16; float32, default Config with 2 penalization updates), objective the
    mean C_D over the last 50 steps, gradient with respect to the radius. For
    T = 100 and 2,000 steps and each checkpoint policy, XLA's buffer assignment
    of the compiled ``value_and_grad`` (``memory_analysis()``, compile only: no
    run) and the memory model of :class:`jvortex.solver.Checkpointing`. Then, in
    subprocesses, the peak RSS of real calls at short horizons (25 and 50
    steps, quick: 100 and 200, without checkpointing, extrapolated linearly to
    2,000 steps; the longer with ``checkpoint=1`` and ``"nested"``) and, full
    only, of the whole 2,000-step gradient with the recommended
    ``checkpoint=1``. Rows::

        {"T", "checkpoint", "segments", "temp_mib", "argument_mib", "output_mib", "total_mib",
         "model_mib" (Checkpointing.peak_states x the state's size), "fits_2gb"}

    and ``rss``: ``{"T", "checkpoint", "peak_rss_mib", "rss_before_mib", "run_increment_mib"}``,
    ``no_checkpoint_per_step_mib`` (slope of the RSS increments) and
    ``no_checkpoint_rss_2000_mib`` (its linear extrapolation).
    """
    res = 16 if quick else 32
    s = _grad_case(res)
    r0 = jnp.asarray(0.5, s.state.omega.dtype)
    state_mib = sum(np.asarray(x).nbytes for x in jax.tree_util.tree_leaves(s.state)) / 2**20
    rows = []
    for T in (100, 2000):
        for ck in (None, 1, "nested", "binomial"):
            plan = solver.checkpoint_plan(T, None, ck)
            t0 = time.perf_counter()
            compiled = jax.jit(jax.value_and_grad(_drag_objective(s, T, ck))).lower(r0).compile()
            mem = _memory(compiled)
            rows.append({"T": T, "checkpoint": ck, "segments": list(plan.segments), **mem,
                         "model_mib": plan.peak_states(T) * state_mib, "compile_s": time.perf_counter() - t0,
                         "fits_2gb": mem.get("total_mib", math.inf) * 2**20 <= GRAD_BUDGET_BYTES})
            del compiled
    # short horizons, long enough that the residuals show above the process's own ~1.1 GiB peak
    short = (100, 200) if quick else (25, 50)
    runs = [(short[0], None), (short[1], None), (short[1], 1), (short[1], "nested")]
    if not quick:  # the real thing: the whole 2,000-step gradient with the recommended setting (~10 min)
        runs.append((2000, 1))
    rss = []
    for T, ck in runs:
        rss.append({"T": T, "checkpoint": ck, **_rss(res, T, ck)})
    slope = (rss[1]["run_increment_mib"] - rss[0]["run_increment_mib"]) / (short[1] - short[0])
    return {
        "name": "grad-memory", "device": _device(), "repeats": 1, "grid": list(s.config.grid.shape),
        "state_mib": state_mib, "rows": rows, "rss": rss, "no_checkpoint_per_step_mib": slope,
        "no_checkpoint_rss_2000_mib": rss[0]["run_increment_mib"] + slope * (2000 - short[0]),
        "rss_2000_checkpointed_fits_2gb": (None if quick else rss[-1]["peak_rss_mib"] * 2**20 <= GRAD_BUDGET_BYTES),
        "notes": ("Compiled value_and_grad of the mean C_D over the last 50 steps w.r.t. the radius (float32). "
                  "temp/argument/output: XLA's buffer assignment (memory_analysis, compile only); total = their "
                  "sum, goal <= 2 GiB at T = 2000. model: Checkpointing.peak_states (STEP_RESIDUALS = "
                  f"{solver.STEP_RESIDUALS} state-sized arrays of residuals per step) x the state's size. rss: "
                  "peak RSS of one real call in a fresh subprocess (whole process: it includes JAX, the case "
                  "and compilation, ~0.75 GiB before the call, and a ~1.1 GiB floor at short horizons); "
                  "run_increment = peak - RSS before the call. Without checkpointing the memory is linear in T, "
                  "so T = 2000 is extrapolated, not run; the full variant runs the 2,000-step gradient with "
                  "checkpoint=1 (rss_2000_checkpointed_fits_2gb: its whole-process peak <= 2 GiB)."),
    }


def grad_cost(quick: bool = False, horizons=None) -> dict:
    r"""Cost of a gradient through T steps: ``value_and_grad`` time / forward time.

    Same case and objective as ``grad-memory`` (256^2 at D/32; quick: 128^2 at
    D/16), for T = 100 and 2,000 (quick: 25 and 100), with the recommended
    ``checkpoint=1`` (every step recomputed once; memory ~ T states plus one
    step's residuals) and ``"nested"``; without checkpointing only where the
    compiled call needs under 3 GiB. Forward: the jitted objective alone.
    Samples of all variants of one T alternate (round-robin), one warm-up call
    each, medians. Rows::

        {"T", "checkpoint", "forward_s", "grad_s" (value_and_grad), "ratio" (goal <= 4),
         "forward_ms_per_step", "total_mib" (compiled call)}

    ``horizons`` overrides the T values (the full T = 2,000 at 256^2 takes hours
    on 2 shared cores: ``grad_cost(False, horizons=(100,))`` runs the first).
    """
    res, default = (16, (25, 100)) if quick else (32, (100, 2000))
    horizons = default if horizons is None else tuple(int(T) for T in horizons)
    reps = _repeats(quick)
    s = _grad_case(res)
    r0 = jnp.asarray(0.5, s.state.omega.dtype)
    rows = []
    for T in horizons:
        fns, mem = {"forward": jax.jit(_drag_objective(s, T, None)).lower(r0).compile()}, {}
        for ck in (1, "nested", None):
            c = jax.jit(jax.value_and_grad(_drag_objective(s, T, ck))).lower(r0).compile()
            mem[ck] = _memory(c).get("total_mib", math.nan)
            if ck is None and not mem[ck] < 3 * 1024:
                continue
            fns[ck] = c
        samples = {k: [] for k in fns}
        for f in fns.values():
            jax.block_until_ready(f(r0))
        for _ in range(reps):
            for k, f in fns.items():
                t0 = time.perf_counter()
                jax.block_until_ready(f(r0))
                samples[k].append(time.perf_counter() - t0)
        med = {k: float(np.median(v)) for k, v in samples.items()}
        for ck in (1, "nested", None):
            row = {"T": T, "checkpoint": ck, "forward_s": med["forward"],
                   "forward_ms_per_step": 1e3 * med["forward"] / T, "total_mib": mem[ck]}
            if ck in med:
                row.update(grad_s=med[ck], ratio=med[ck] / med["forward"])
            else:
                row.update(grad_s=None, ratio=None, skipped=f"needs {mem[ck]:.0f} MiB")
            rows.append(row)
    return {
        "name": "grad-cost", "device": _device(), "repeats": reps, "grid": list(s.config.grid.shape), "rows": rows,
        "notes": ("value_and_grad of the mean C_D over the last 50 steps w.r.t. the radius / the forward "
                  "objective, same T, float32, interleaved samples (medians); goal ratio <= 4. checkpoint=1 "
                  "stores one state per step and recomputes each step once in the backward pass; 'nested' "
                  "adds a second level (one more recomputation, O(sqrt T) states). Timings on a shared "
                  "machine are noisy: compare ratios, not absolute times."),
    }


# ----------------------------------------------------------------- constants
def _compile_stats(fn, *args) -> dict:
    """Lowering + compile time, HLO text size and serialized executable size of ``jax.jit(fn)(*args)``."""
    from jax.experimental import serialize_executable

    t0 = time.perf_counter()
    lowered = jax.jit(fn).lower(*args)
    t1 = time.perf_counter()
    compiled = lowered.compile()
    t2 = time.perf_counter()
    blob = serialize_executable.serialize(compiled)[0]
    return {"lower_s": t1 - t0, "compile_s": t2 - t1, "hlo_chars": len(lowered.as_text()), "executable_bytes": len(blob)}


def constants_cost(quick: bool = False) -> dict:
    """Compile time and executable size of one unbounded step with its free-space kernel transform closed over
    (baked into the program, as before) or passed as an argument (as ``simulate`` and the runner do now)."""
    n = 128 if quick else 512
    h = 1.0 / 32
    grid = Grid((n, n), -n * h / 2, n * h / 2, "unbounded")
    cfg = solver.Config(grid)
    X, Y = grid.mesh()
    w = jnp.asarray(np.exp(-(X**2 + Y**2) / 0.1), jnp.float32)
    state = solver.init_state(cfg, w)
    params = solver.make_params(NU, 0.01, dtype=jnp.float32)
    consts = solver.constants(cfg, jnp.float32)
    rows = []
    for how in ("closed over", "argument"):
        jax.clear_caches()
        if how == "closed over":
            st = _compile_stats(solver.make_step(cfg), state, params)
        else:
            st = _compile_stats(lambda s, p, c: solver.make_step(cfg, c)(s, p), state, params, consts)
        rows.append({"n": n, "constants": how, **st})
    green = int(np.prod(consts["green"].shape)) * consts["green"].dtype.itemsize
    return {"name": "constants", "device": _device(), "repeats": 1, "rows": rows, "green_bytes": green,
            "notes": ("One jitted make_step on an unbounded grid (float32). The free-space kernel transform "
                      f"({green / 2**20:.1f} MiB of complex64) is either a constant of the program or an argument. "
                      "Times are one compilation each (after jax.clear_caches), noisy on a shared machine.")}


# ----------------------------------------------------------------- runner
def runner_overhead(quick: bool = False) -> dict:
    """Wall time of ``jvortex run``'s loop (``run_setup`` writing the HDF5 run file) over the pure compute time of
    the same chunks (chained on the device, no host work), on the README's main job (``cylinder-impulsive``)."""
    import tempfile

    from jvortex.app import io
    from jvortex.app.cases import get_case
    from jvortex.app.runner import chunk_fn, chunking, output_spec, run_setup

    case = get_case("cylinder-impulsive")
    s = case.setup(case.params({}))
    if quick:
        s.n_steps = 4 * s.save_every
    every, n_chunks = chunking(s)
    chunk = chunk_fn(s.config, every)
    consts = solver.constants(s.config, s.state.omega.dtype)

    def compute():
        state = s.state
        for _ in range(n_chunks):
            state, traj, _, status = chunk(state, s.params, consts)
        return jax.block_until_ready((state, traj, status))

    tmp = tempfile.mkdtemp(prefix="jvortex-bench-runner-")

    def loop(overlap):
        def run():
            path = os.path.join(tmp, f"run-{time.perf_counter_ns()}.h5")
            with io.RunWriter(path, s.config.grid, output_spec(s), {"case": case.name}) as w:
                run_setup(s, w, progress=False, overlap=overlap)
            os.remove(path)
            return jnp.zeros(())
        return run

    reps = _repeats(quick)
    t = _interleaved({"compute": compute, "runner": loop(True), "blocking": loop(False)}, reps, min_sample_s=0.0)
    return {
        "name": "runner", "device": _device(), "repeats": reps,
        "rows": [{"case": case.name, "grid": list(s.config.grid.shape), "steps": n_chunks * every, "chunks": n_chunks,
                  "compute_s": t["compute"], "runner_s": t["runner"], "blocking_s": t["blocking"],
                  "ratio": t["runner"] / t["compute"], "blocking_ratio": t["blocking"] / t["compute"]}],
        "notes": ("run_setup with a RunWriter (HDF5, gzip snapshots, XDMF after every chunk) over the same chunks "
                  "chained on the device with no host work; goal ratio <= 1.05. 'blocking' is the loop that waits "
                  "for each chunk and writes it before dispatching the next (overlap=False)."),
    }


# ----------------------------------------------------------------- memory
#: the issue's goals: bytes of one float32 step at 256^3 periodic and at 128^3 unbounded
MEMORY_GOAL_BYTES = 4 * 2**30


def _constant_shapes(config, dtype) -> dict:
    """``jax.ShapeDtypeStruct`` of :func:`jvortex.solver.config.constants` without computing them (compile-only
    memory analysis of large grids): the doubled box's real-transform shape."""
    grid = config.grid
    if grid.all_periodic:
        return {}
    spec = tuple(2 * n for n in grid.shape[:-1]) + (grid.shape[-1] + 1,)
    cdt = jnp.result_type(jnp.dtype(dtype), jnp.complex64)
    out = {"green": jax.ShapeDtypeStruct((grid.ndim,) + spec, cdt)}
    if grid.ndim == 3 and config.reproject_period > 0 and config.reprojection_form == "spectral":
        out["potential"] = jax.ShapeDtypeStruct(spec, jnp.dtype(dtype))
    return out


def _memory_row(boundary: str, n: int) -> dict:
    """XLA's buffer assignment (compile only) of one 3-D float32 step and of ``value_and_grad`` of a loss of one
    step (a checkpointed rollout's backward holds one step's residuals at a time), in bytes per grid node."""
    grid = Grid((n, n, n), -math.pi, math.pi, boundary)
    cfg = solver.Config(grid)
    dtype = jnp.float32
    w = jax.ShapeDtypeStruct(cfg.omega_shape, dtype)
    params = solver.make_params(1 / 1600, 0.01)
    consts = _constant_shapes(cfg, dtype)
    state = jax.eval_shape(lambda w: solver.init_state(cfg, w), w)

    def step(s, c):
        return solver.make_step(cfg, c or None)(s, params)

    def loss(w, c):
        return jnp.sum(step(solver.init_state(cfg, w), c).omega ** 2)

    t0 = time.perf_counter()
    fwd = _memory(jax.jit(step).lower(state, consts).compile())
    bwd = _memory(jax.jit(jax.value_and_grad(loss)).lower(w, consts).compile())
    nodes = n**3
    return {"boundary": boundary, "n": n, "step_mib": fwd["total_mib"], "step_temp_mib": fwd["temp_mib"],
            "step_bytes_per_node": fwd["total_mib"] * 2**20 / nodes, "grad_step_mib": bwd["total_mib"],
            "grad_step_bytes_per_node": bwd["total_mib"] * 2**20 / nodes,
            "constants_mib": sum(math.prod(c.shape) * c.dtype.itemsize for c in consts.values()) / 2**20,
            "compile_s": time.perf_counter() - t0}


def _rollout_memory_row(n: int, n_steps: int, checkpoint, run: bool) -> dict:
    """XLA's buffer assignment (compile only) of ``value_and_grad`` through a checkpointed ``n_steps`` rollout of the
    Taylor-Green vortex on the periodic ``n``-cubed box (float32, default Config, Re 1600, dt 0.04): the final mean
    energy with respect to the viscosity and the initial vorticity's amplitude; with ``run`` also the forward and
    gradient wall times (one call of each compiled program)."""
    grid = Grid((n, n, n), 0.0, 2 * math.pi, "periodic")
    cfg = solver.Config(grid)
    w0 = jnp.asarray(tg3d.initial_vorticity(grid), jnp.float32)
    sim = solver.make_simulate(cfg, n_steps, n_steps, save_fields=False, checkpoint=checkpoint, on_failure="flag")
    velocity = make_velocity_solver(grid)

    def loss(p):
        nu, amp = p[0], p[1]
        final, _ = sim(solver.init_state(cfg, amp * w0), solver.make_params(nu, 0.04, ndim=3))
        return 0.5 * jnp.mean(jnp.sum(velocity(final.omega) ** 2, axis=0))

    p = jnp.asarray([1 / 1600, 1.0], jnp.float32)
    t0 = time.perf_counter()
    fwd_c = jax.jit(loss).lower(p).compile()
    bwd_c = jax.jit(jax.value_and_grad(loss)).lower(p).compile()
    row = {"n": n, "steps": n_steps, "checkpoint": str(checkpoint), "forward": _memory(fwd_c),
           "gradient": _memory(bwd_c), "compile_s": time.perf_counter() - t0}
    row["gradient_bytes_per_node"] = row["gradient"].get("total_mib", float("nan")) * 2**20 / n**3
    if run:
        for name, fn in (("forward", fwd_c), ("gradient", bwd_c)):  # compiled already: one timed call each
            t0 = time.perf_counter()
            out = jax.block_until_ready(fn(p))
            row[f"{name}_s"] = time.perf_counter() - t0
        value, grad = out
        row["value"], row["grad"] = float(value), [float(g) for g in grad]
        row["gradient_over_forward"] = row["gradient_s"] / row["forward_s"]
    return row


def memory_cost(quick: bool = False) -> dict:
    """Memory of a 3-D step from XLA's buffer assignment (``memory_analysis()`` of the compiled program: arguments,
    outputs and temporaries; compile only, nothing runs), periodic and unbounded, and of the gradient of one step."""
    cases = ([("periodic", 32), ("unbounded", 24)] if quick else
             [("periodic", 64), ("periodic", 128), ("periodic", 256), ("unbounded", 64), ("unbounded", 128)])
    rows = [_memory_row(b, n) for b, n in cases]
    rollouts = [_rollout_memory_row(n, steps, c, run) for n, steps, c, run in
                ([(16, 8, 1, True)] if quick else [(64, 200, 1, True), (64, 200, "nested", False)])]
    goals = {}
    for r in rows:
        if (r["boundary"], r["n"]) in (("periodic", 256), ("unbounded", 128)):
            goals[f"{r['boundary']} {r['n']}^3 step under 4 GiB"] = r["step_mib"] * 2**20 < MEMORY_GOAL_BYTES
    return {
        "name": "memory", "device": _device(), "rows": rows, "rollouts": rollouts, "goals": goals,
        "notes": ("Default 3-D Config (dimension-split transport, M4', float32), the Taylor-Green box; step_*: one "
                  "jitted make_step (state, parameters and the free-space constants as arguments); grad_step_*: "
                  "jax.value_and_grad of sum(omega^2) after one step with respect to the initial vorticity; "
                  "*_mib = temp + argument + output buffers (XLA memory_analysis), bytes per node = that / n^3. "
                  "Goals: a 256^3 periodic step and a 128^3 unbounded step under 4 GiB. rollouts: value_and_grad of "
                  "the final mean energy through a checkpointed Taylor-Green rollout (make_simulate checkpoint=1 or "
                  "'nested') with respect to (nu, amplitude), its buffers and (checkpoint=1, and the quick run) its wall times: "
                  "one call of each compiled program."),
    }


# ----------------------------------------------------------------- vs-jaxcfd-3d
def _tgv_jaxcfd(n: int, t_end: float, save_dt: float, courant: float = 0.5, convect: str = "van-leer"):
    """A jitted jax-cfd finite-volume run of the Taylor-Green vortex at Re 1600 on the periodic ``n``-cubed box:
    ``(fn, info)`` with ``fn()`` the mean kinetic energy every ``save_dt`` (``info["t"]``), from the start.

    ``jax_cfd.base.equations.semi_implicit_navier_stokes`` (staggered grid, second-order finite volumes, explicit
    advection and diffusion, the pressure by ``solve_fast_diag``: an FFT Poisson solve; the package's default
    time stepper) with its own stable step at Courant ``courant``, shortened to land on the saves. ``convect``:
    ``"van-leer"`` (the package's default, ``advect_van_leer_using_limiters``) or ``"linear"``
    (``advection.convect_linear``, central, not limited)."""
    import jax_cfd.base as cfd

    grid = cfd.grids.Grid((n, n, n), domain=((0, 2 * math.pi),) * 3)
    nu = 1 / 1600
    dt_max = cfd.equations.stable_time_step(1.0, courant, nu, grid)
    per_save = max(1, math.ceil(save_dt / dt_max - 1e-9))
    dt = save_dt / per_save
    n_saves = int(round(t_end / save_dt))
    fns = (lambda x, y, z: jnp.sin(x) * jnp.cos(y) * jnp.cos(z), lambda x, y, z: -jnp.cos(x) * jnp.sin(y) * jnp.cos(z),
           lambda x, y, z: jnp.zeros_like(x))
    bc = cfd.boundaries.periodic_boundary_conditions(3)
    v0 = cfd.initial_conditions.initial_velocity_field(fns, grid, velocity_bc=(bc,) * 3)
    v0 = tuple(cfd.grids.GridVariable(cfd.grids.GridArray(v.data.astype(jnp.float32), v.offset, v.grid), v.bc)
               for v in v0)
    if convect not in ("van-leer", "linear"):
        raise ValueError(f"convect={convect!r}: allowed values are 'van-leer' and 'linear'")
    step = cfd.equations.semi_implicit_navier_stokes(
        density=1.0, viscosity=nu, dt=dt, grid=grid,
        convect=cfd.advection.convect_linear if convect == "linear" else None)
    save = cfd.funcutils.repeated(step, per_save)

    def energy(v):
        return 0.5 * sum(jnp.mean(c.data.astype(jnp.float32) ** 2) for c in v)

    run = jax.jit(cfd.funcutils.trajectory(save, n_saves, lambda v: energy(v), start_with_input=False))
    compiled = run.lower(v0).compile()
    e0 = energy(v0)

    def fn():
        e = compiled(v0)[1]
        return jnp.concatenate([e0[None], e])

    return fn, {"solver": "jax-cfd", "n": n, "convect": convect, "dt": dt, "steps": per_save * n_saves,
                "courant": courant, "t": save_dt * np.arange(n_saves + 1)}


def _tgv_jvortex(n: int, dt: float, t_end: float, save_dt: float):
    """A jitted jvortex run of the Taylor-Green vortex (the default 3-D Config of the ``taylor-green-3d`` case):
    ``(fn, info)`` with ``fn()`` the mean kinetic energy every ``save_dt``, from the start."""
    p = tg3d.CASE.params({"n": n, "dt": dt, "t_end": t_end, "save_dt": save_dt})
    s = tg3d.setup(p)
    run = jax.jit(solver.make_simulate(s.config, s.n_steps, s.save_every, save_fields=False))
    compiled = run.lower(s.state, s.params).compile()
    box = (2 * math.pi) ** 3
    e0 = 0.5 * jnp.mean(jnp.sum(solver.config.operators(s.config).solve(s.state.omega) ** 2, axis=0))

    def fn():
        traj = compiled(s.state, s.params)[1]
        return jnp.concatenate([e0[None], traj.diagnostics["energy"] / box])

    n_saves = s.n_steps // s.save_every
    return fn, {"solver": "jvortex", "n": n, "dt": float(s.params.dt), "steps": s.n_steps,
                "kernel": s.config.kernel, "advection": "split" if s.config.split_transport else "tensor",
                "t": float(s.params.dt) * s.save_every * np.arange(n_saves + 1)}


def vs_jaxcfd_3d(quick: bool = False) -> dict:
    """The Taylor-Green vortex at Re 1600 to t = 10 by jax-cfd's 3-D finite-volume solver and by jvortex, in one run:
    the error of the peak -dE/dt against the DNS and the wall time, with jvortex's speed-up at equal error."""
    t_ref, _, d_ref, _ = tg3d.load_reference()
    k = int(np.argmax(d_ref))
    peak_ref, t_peak_ref = float(d_ref[k]), float(t_ref[k])
    if quick:
        t_end, save_dt = 1.0, 0.1
        cfd_runs, jv_runs = ((24, "van-leer"), (24, "linear"), (32, "van-leer")), ((24, 0.05), (32, 0.05))
    else:  # central (linear) advection blows up with jax-cfd's default time stepper: shown once, at 64^3
        t_end, save_dt = 10.0, 0.1
        cfd_runs = ((64, "van-leer"), (64, "linear"), (96, "van-leer"), (128, "van-leer"), (192, "van-leer"))
        jv_runs = ((64, 0.04), (96, 0.03), (128, 0.025))
    rows, curve = [], []
    makers = [functools.partial(_tgv_jaxcfd, n, t_end, save_dt, convect=c) for n, c in cfd_runs]
    makers += [functools.partial(_tgv_jvortex, n, dt, t_end, save_dt) for n, dt in jv_runs]
    for make in makers:  # one at a time: a 192^3 program and its buffers are large
        t0 = time.perf_counter()
        fn, info = make()  # compiles
        compile_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        E = np.asarray(jax.block_until_ready(fn()), np.float64)
        wall = time.perf_counter() - t0
        t = info.pop("t")
        tm, rate = 0.5 * (t[1:] + t[:-1]), -np.diff(E) / np.diff(t)
        if quick:  # t <= 1: the laminar decay; error against the DNS's -dE/dt over 0.5 <= t <= t_end
            keep = tm >= 0.5
            err = float(np.max(np.abs(rate[keep] - np.interp(tm[keep], t_ref, d_ref)) / np.interp(tm[keep], t_ref, d_ref)))
            peak, t_peak = float(rate[keep].max()), float(tm[keep][np.argmax(rate[keep])])
        else:
            j = int(np.argmax(rate))
            peak, t_peak = float(rate[j]), float(tm[j])
            err = abs(peak / peak_ref - 1)
        row = dict(info, wall_s=wall, compile_s=compile_s, peak=peak, t_peak=t_peak, error=err,
                   finite=bool(np.all(np.isfinite(E))), E_end_over_E0=float(E[-1] / E[0]))
        rows.append(row)
        if info["solver"] == "jax-cfd":
            curve.append((err, wall))
    for r in rows:
        eq, basis = _equal_error_wall(curve, r["error"])
        r["jaxcfd_wall_at_equal_error_s"], r["equal_error_basis"] = eq, basis
        r["speedup_at_equal_error"] = None if eq is None else eq / r["wall_s"]
    return {
        "name": "vs-jaxcfd-3d", "device": _device(), "rows": rows,
        "reference": {"peak": peak_ref, "t_peak": t_peak_ref, "source": tg3d.CITATION},
        "notes": (f"Taylor-Green vortex, Re 1600, periodic (2 pi)^3, float32, t = 0..{t_end:g}, the mean kinetic "
                  f"energy every {save_dt:g}; -dE/dt by differences of the saves. error: |peak -dE/dt / DNS - 1| "
                  "(quick, t <= 1: the largest relative deviation from the DNS's -dE/dt over 0.5 <= t <= 1). "
                  "jax-cfd: equations.semi_implicit_navier_stokes (2nd-order finite volumes on a staggered grid, "
                  "explicit advection and diffusion, the package's default time stepper, FFT pressure solve) at "
                  "Courant 0.5 of a unit velocity, with its default advection (van Leer limiters; convect_linear, "
                  "central, blows up with the default time stepper: one row at 64^3); jvortex: the taylor-green-3d case's Config (split transport, "
                  "Lambda6,4) at the case's study steps. Wall: one timed run of the compiled program (each run is "
                  "up to minutes long), compile excluded. Equal-error speed-up as in vs-jaxcfd: jax-cfd's "
                  "(error, wall) frontier interpolated log-log, 'bound' above its largest error, 'lower bound' below "
                  "its smallest (the costliest jax-cfd run, none of which was as accurate)."),
    }


BENCHMARKS: dict[str, Callable[[bool], dict]] = {
    "step-cost": step_cost,
    "remesh": remesh_cost,
    "split": split_cost,
    "vs-jaxcfd": vs_jaxcfd,
    "vs-jaxcfd-3d": vs_jaxcfd_3d,
    "bodies": bodies_overhead,
    "coupling": coupling_overhead,
    "ensemble": ensemble,
    "grad-cost": grad_cost,
    "grad-memory": grad_memory,
    "runner": runner_overhead,
    "constants": constants_cost,
    "memory": memory_cost,
}
