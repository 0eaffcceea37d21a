r"""Decaying 2-D turbulence (periodic), against jax-cfd's pseudo-spectral solver.

The initial field is jax-cfd's random ``filtered_velocity_field`` (peak
wavenumber 4, maximum speed 7) on :math:`[0, 2\pi)^2`, as vorticity
(:func:`jvortex.app.interop.filtered_vorticity`; jax-cfd's staggered velocity
samples are taken as periodic nodes, and since every solver here starts from
the same vorticity array that is consistent). At :math:`\nu = 10^{-3}` the
enstrophy cascade reaches the 256² grid scale by :math:`t = 0.5`: 0.46 % of
the reference enstrophy (6.8 % of the L2 norm of :math:`\omega`) then lies
at :math:`64 \le |k| < 128`, a band no 256² solver gets right (jax-cfd's 2/3
rule drops :math:`|k| > 85` from the nonlinear term; remeshing kernels damp
it), so every 256² error below is dominated by the smallest scales.

Validation (``validate``): the same 256² field is run to ``t_end`` by

* jvortex (each kernel; RK4, Lagrangian CFL 0.5, stencil remeshing with
  ``max_shift`` large enough for that step);
* jax-cfd's pseudo-spectral ``NavierStokes2D`` (2/3-rule dealiasing) with
  Crank-Nicolson RK4 at its own stable step
  (``stable_time_step(max_velocity, 0.5, nu, grid)``);

and both are compared with a 512² jax-cfd reference started from the 256²
field spectrally upsampled (:func:`jvortex.app.interop.spectral_resample`), so
all runs start from the identical field; the reference is spectrally
truncated back to 256² for the comparison (relative L2 vorticity error).

jax-cfd: D. Kochkov, J. A. Smith, A. Alieva, Q. Wang, M. P. Brenner & S. Hoyer
(2021), "Machine learning-accelerated computational fluid dynamics", PNAS 118,
e2101784118; the spectral solver: G. Dresdner, D. Kochkov, P. Norgaard,
L. Zepeda-Núñez, J. A. Smith, M. P. Brenner & S. Hoyer (2022), "Learning to
correct spectral methods for simulating turbulent flows", arXiv:2207.00556.

What limits jvortex's accuracy here (measured at 256², t = 0.5; details in
the comments at ``FACTOR`` and in ``jvortex bench vs-jaxcfd``):

* the remeshing kernel: the error sits at :math:`|k| > 32`; enstrophy kept
  in :math:`64 \le |k| < 96` after 29 steps: M4' 66 %, Λ4,2 80 %, Λ6,4 89 %
  (error 5.9 %, 2.8 %, 2.0 %);
* the number of remeshings: at a fixed kernel a *smaller* step is *less*
  accurate (Λ4,2, RK2: 4.2 % with 104 steps, 6.2 % with 417);
* the time step: RK2's error grows at the large scales with the step (Λ4,2:
  3.7 % at Lagrangian CFL 0.25, 8.1 % at 0.43); RK4 at 0.43 gives 2.8 %,
  hence RK4 by default;
* ``max_shift``: the stencil form bounds the step by
  :math:`0.9(M - \tfrac12)h/\max|u - \bar u|`; with the package default
  :math:`M = 2` that is Lagrangian CFL 0.12 here (104 steps), with
  :math:`M = 6` CFL 0.43 (29 steps). Stencil and scatter remeshing give the
  same result (to round-off); scatter is 2-30x slower per particle (M4'
  to Λ6,4, ``jvortex bench remesh``).

The helpers (:func:`initial_vorticity`, :func:`reference`,
:func:`jaxcfd_program`, :func:`jvortex_program`, :func:`run_programs`,
:func:`rel_l2`) are shared with :mod:`jvortex.app.bench`.
"""

from __future__ import annotations

import functools
import math
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from jvortex import solver
from jvortex.app.cases.base import Case, Check, Setup, Validation, steps_for, x64
from jvortex.app.interop import filtered_vorticity, spectral_resample, to_jax_cfd_grid
from jvortex.app.plotting import figure, save, vorticity_image
from jvortex.core.grid import Grid

CITATION = (
    "Reference: jax-cfd pseudo-spectral Navier-Stokes (Crank-Nicolson RK4, 2/3 dealiasing) at 2x resolution. "
    "D. Kochkov et al. (2021), 'Machine learning-accelerated computational fluid dynamics', PNAS 118, e2101784118; "
    "G. Dresdner et al. (2022), 'Learning to correct spectral methods for simulating turbulent flows', "
    "arXiv:2207.00556."
)

KERNELS = ("m4p", "lambda42", "lambda64")

# The validation runs: grid, reference grid, final time. The quick run is the
# same kind of field on 128^2 (reference 256^2) to t = 0.25. (64^2 is too
# coarse for a meaningful comparison: its initial field already has ~5 % of
# its L2 norm in scales no 64^2 solver keeps, jax-cfd's error at t = 0.1 is 5 %.)
FULL = {"n": 256, "ref_n": 512, "t_end": 0.5}
QUICK = {"n": 128, "ref_n": 256, "t_end": 0.25}

# Tolerance. Relative L2 vorticity error e against the 2x jax-cfd reference.
#
# * Checked kernels: the fourth- and sixth-order ones (Λ4,2, Λ6,4). With RK4
#   at Lagrangian CFL <= 0.5 the time error is small next to the spatial one
#   (measured at 256^2: the error in wavenumbers |k| < 8 is ~1e-3, and a
#   smaller dt makes the total error *larger*, 2.8 % -> 3.0 % -> 4.2 % for
#   dt = 0.017 -> 0.010 -> 0.0048, because every step remeshes once more), so
#   e measures the spatial discretisation: remeshing/interpolation error plus
#   the scales the grid cannot hold -- the same limit that sets jax-cfd's
#   error on that grid. A fourth-order remeshed particle method without
#   dealiasing should then do at least as well as the 2/3-dealiased spectral
#   solver on the same grid (which discards the top third of the wavenumbers
#   in the nonlinear term): FACTOR = 1, i.e. e_jvortex <= e_jax-cfd.
# * Absolute bound: e <= ABS_TOL, so a run that merely matches a bad jax-cfd
#   result cannot pass. 256^2, t = 0.5: 5 % (the energy-containing and
#   inertial scales must be right; only the near-grid-scale band may be off);
#   the same 5 % for the quick 128^2 run to t = 0.25.
# * M4' (second order) is shown for information, not checked: its dissipation
#   of the near-grid scales makes it worse than jax-cfd here (see the table).
#
# Measured when this was written (float32, CPU): 256^2, t = 0.5: jax-cfd
# 4.8 %, jvortex Λ4,2 2.8 %, Λ6,4 2.0 %, M4' 5.9 % (RK4, CFL 0.5, max_shift 6);
# quick 128^2, t = 0.25: jax-cfd 5.6 %, Λ4,2 3.8 %. The 512^2 reference differs
# from a 1024^2 one by 0.11 % (relative L2 at 256^2, t = 0.5), so the
# reference error is negligible next to the tolerances.
CHECKED_KERNELS = ("lambda42", "lambda64")
FACTOR = 1.0
ABS_TOL = {256: 0.05, 128: 0.05}


def make_grid(n: int) -> Grid:
    r"""The periodic ``n`` x ``n`` grid on :math:`[0, 2\pi)^2`."""
    return Grid((n, n), 0.0, 2 * math.pi, "periodic")


def initial_vorticity(n: int, seed: int = 0, max_velocity: float = 7.0, peak_wavenumber: float = 4.0) -> np.ndarray:
    """jax-cfd's filtered random field on the ``n``-squared periodic grid, as float32 vorticity (numpy)."""
    return np.asarray(filtered_vorticity(make_grid(n), seed, max_velocity, peak_wavenumber), np.float32)


def rel_l2(a, ref) -> float:
    r"""Relative L2 error :math:`\|a - a_\mathrm{ref}\|_2/\|a_\mathrm{ref}\|_2`, computed in float64."""
    a, ref = np.asarray(a, np.float64), np.asarray(ref, np.float64)
    return float(np.linalg.norm(a - ref) / np.linalg.norm(ref))


class Program:
    """A compiled run: ``fn(*args)`` to the final time, ``finish(out) -> (omega, info)``.

    Built by :func:`jaxcfd_program` and :func:`jvortex_program`; run by
    :func:`run_programs`, which times several programs interleaved.
    """

    def __init__(self, fn, args, info, finish):
        t0 = time.perf_counter()
        self.fn = jax.jit(fn).lower(*args).compile()
        self.args = args
        self.info = dict(info, compile_s=time.perf_counter() - t0)
        self.finish = finish


def run_programs(programs, repeats: int = 1):
    """Run every program ``max(repeats, 1)`` times, the samples of all programs interleaved
    (round-robin, so a shared machine's load affects them alike).

    Returns ``[(omega, info)]`` with ``info["wall_s"]`` the median run time
    (compilation excluded) and ``info["wall_samples_s"]``.
    """
    samples = [[] for _ in programs]
    outs = [None] * len(programs)
    for _ in range(max(1, int(repeats))):
        for i, prog in enumerate(programs):
            t0 = time.perf_counter()
            outs[i] = jax.block_until_ready(prog.fn(*prog.args))
            samples[i].append(time.perf_counter() - t0)
    results = []
    for prog, out, ts in zip(programs, outs, samples):
        omega, extra = prog.finish(out)
        results.append((omega, dict(prog.info, **extra, wall_s=float(np.median(ts)), wall_samples_s=ts)))
    return results


def jaxcfd_dt(n: int, nu: float, max_velocity: float = 7.0, courant: float = 0.5) -> float:
    """jax-cfd's own stable step on the ``n``-squared grid (advective CFL ``courant``)."""
    import jax_cfd.base as cfd

    return float(cfd.equations.stable_time_step(max_velocity, courant, nu, to_jax_cfd_grid(make_grid(n))))


def jaxcfd_program(omega0, nu: float, t_end: float, dt: float | None = None, *, max_velocity: float = 7.0,
                   courant: float = 0.5) -> Program:
    """jax-cfd's pseudo-spectral ``NavierStokes2D`` (2/3 dealiasing), Crank-Nicolson RK4, from ``omega0``.

    ``dt`` defaults to :func:`jaxcfd_dt` at ``courant``; it is shortened so
    that an integer number of steps lands on ``t_end``.
    """
    from jax_cfd.base import funcutils
    from jax_cfd.spectral import equations, time_stepping

    n = omega0.shape[0]
    dt_max = jaxcfd_dt(n, nu, max_velocity, courant) if dt is None else float(dt)
    n_steps = max(1, math.ceil(t_end / dt_max - 1e-9))
    dt = t_end / n_steps
    eq = equations.NavierStokes2D(nu, to_jax_cfd_grid(make_grid(n)), smooth=True)
    run = funcutils.repeated(time_stepping.crank_nicolson_rk4(eq, dt), n_steps)

    def fn(w):
        return jnp.fft.irfftn(run(jnp.fft.rfftn(w)), s=(n, n))

    def finish(out):
        out = np.asarray(out)
        return out, {"finite": bool(np.all(np.isfinite(out)))}

    info = {"solver": "jax-cfd", "n": n, "dt": dt, "n_steps": n_steps, "courant": courant}
    return Program(fn, (jnp.asarray(omega0, jnp.float32),), info, finish)


def jvortex_program(omega0, nu: float, t_end: float, *, kernel: str = "lambda42", scheme: str = "rk4",
                    remesh: str = "stencil", max_shift: int = 6, cfl: float = 0.5,
                    dt: float | None = None) -> Program:
    """jvortex from ``omega0`` to ``t_end``; the step is the least of :func:`jvortex.dt_limits` (or ``dt``),
    shortened to land on ``t_end``. ``info["overflow"]`` True means the stencil remesher could not
    represent a displacement: the result is invalid."""
    n = omega0.shape[0]
    cfg = solver.Config(make_grid(n), kernel=kernel, scheme=scheme, remesh=remesh, max_shift=max_shift)
    w = jnp.asarray(omega0, jnp.float32)
    limits = solver.dt_limits(cfg, w, nu, cfl=cfl)
    dt_max = min(limits.values()) if dt is None else float(dt)
    n_steps = max(1, math.ceil(t_end / dt_max - 1e-9))
    dt = t_end / n_steps
    run = solver.make_simulate(cfg, n_steps, save_fields=False)

    def finish(out):
        final, traj = out
        omega = np.asarray(final.omega)
        return omega, {"overflow": bool(final.overflow), "finite": bool(np.all(np.isfinite(omega))),
                       "lagrangian_cfl": float(np.asarray(traj.diagnostics["lagrangian_cfl"])[-1])}

    info = {"solver": "jvortex", "n": n, "kernel": kernel, "scheme": scheme, "remesh": remesh,
            "max_shift": max_shift, "cfl": cfl, "dt": dt, "n_steps": n_steps,
            "dt_limit": "given" if dt_max != min(limits.values()) else min(limits, key=limits.get)}
    return Program(run, (solver.init_state(cfg, w), solver.make_params(nu, dt)), info, finish)


def run_jaxcfd(omega0, nu: float, t_end: float, dt: float | None = None, *, max_velocity: float = 7.0,
               courant: float = 0.5, repeats: int = 1):
    """:func:`jaxcfd_program` run ``repeats`` times: ``(omega, info)``."""
    return run_programs([jaxcfd_program(omega0, nu, t_end, dt, max_velocity=max_velocity, courant=courant)],
                        repeats)[0]


def run_jvortex(omega0, nu: float, t_end: float, repeats: int = 1, **kw):
    """:func:`jvortex_program` (keywords ``kernel, scheme, remesh, max_shift, cfl, dt``) run ``repeats``
    times: ``(omega, info)``."""
    return run_programs([jvortex_program(omega0, nu, t_end, **kw)], repeats)[0]


@functools.lru_cache(maxsize=8)
def _reference(n, ref_n, nu, t_end, seed, max_velocity, peak_wavenumber):
    w0 = initial_vorticity(n, seed, max_velocity, peak_wavenumber)
    big, info = run_jaxcfd(spectral_resample(w0, (ref_n, ref_n)).astype(np.float32), nu, t_end,
                           max_velocity=max_velocity)
    return w0, spectral_resample(big, (n, n)), info


def reference(n: int, ref_n: int, nu: float, t_end: float, seed: int = 0, max_velocity: float = 7.0,
              peak_wavenumber: float = 4.0):
    """``(omega0, reference, info)``: the ``n``-squared initial field and the ``ref_n``-squared jax-cfd
    solution at ``t_end`` from its spectral upsampling, truncated back to ``n``-squared (cached)."""
    w0, ref, info = _reference(int(n), int(ref_n), float(nu), float(t_end), int(seed), float(max_velocity),
                               float(peak_wavenumber))
    return w0.copy(), ref.copy(), dict(info)


# ----------------------------------------------------------------- the case
def setup(p) -> Setup:
    """jax-cfd's filtered random field (:func:`initial_vorticity`) on the periodic ``n``-squared grid
    with the case's kernel, scheme and remeshing; the step is at most
    :func:`jvortex.solver.stable_dt` at Lagrangian CFL ``cfl``, shortened to end on ``t_end``
    (``extras["dt_limits"]`` holds every limit).
    """
    n = p["n"]
    config = solver.Config(make_grid(n), kernel=p["kernel"], scheme=p["scheme"], remesh=p["remesh"],
                           max_shift=p["max_shift"])
    omega = jnp.asarray(initial_vorticity(n, p["seed"], p["max_velocity"], p["peak_wavenumber"]))
    limits = solver.dt_limits(config, omega, p["nu"], cfl=p["cfl"])
    n_steps, save_every, dt = steps_for(p["t_end"], solver.stable_dt(config, omega, p["nu"], cfl=p["cfl"]))
    params = solver.make_params(p["nu"], dt)
    return Setup(config, solver.init_state(config, omega), params, n_steps, save_every, {"dt_limits": limits})


def validate(quick: bool = False, outdir: str = "validation") -> Validation:
    """Runs in float32, both solvers' default (also when ``jax_enable_x64`` is on: jax-cfd's CN-RK4 then
    promotes its carry to complex128 and fails inside its scan)."""
    with x64(False):
        return _validate(quick, outdir)


def _validate(quick, outdir):
    run = QUICK if quick else FULL
    n, ref_n, t_end = run["n"], run["ref_n"], run["t_end"]
    p = CASE.params()
    nu = p["nu"]
    w0, ref, ref_info = reference(n, ref_n, nu, t_end, p["seed"], p["max_velocity"], p["peak_wavenumber"])
    kernels = (p["kernel"],) if quick else KERNELS
    specs = [dict(kernel=k, scheme=p["scheme"], remesh=p["remesh"], max_shift=p["max_shift"], cfl=p["cfl"])
             for k in kernels]
    if not quick:  # the package's default step (RK2, max_shift 2) for comparison: not checked
        specs.append(dict(kernel=p["kernel"], scheme="rk2", remesh=p["remesh"], max_shift=2, cfl=p["cfl"]))
    programs = [jaxcfd_program(w0, nu, t_end, max_velocity=p["max_velocity"])]
    programs += [jvortex_program(w0, nu, t_end, **spec) for spec in specs]
    (cfd_w, cfd_info), *jv_results = run_programs(programs, 1)
    e_cfd = rel_l2(cfd_w, ref)
    rows = [
        {"solver": "jax-cfd (reference)", "n": ref_n, "dt": ref_info["dt"], "steps": ref_info["n_steps"],
         "rel_l2_error": 0.0, "wall_s": ref_info["wall_s"]},
        {"solver": "jax-cfd", "n": n, "dt": cfd_info["dt"], "steps": cfd_info["n_steps"], "rel_l2_error": e_cfd,
         "wall_s": cfd_info["wall_s"]},
    ]
    checks = []
    fields = {}
    abs_tol = ABS_TOL[n]
    for i, (w, info) in enumerate(jv_results):
        kernel = info["kernel"]
        e = rel_l2(w, ref) if info["finite"] else math.inf
        rows.append({"solver": f"jvortex {kernel}", "n": n, "dt": info["dt"], "steps": info["n_steps"],
                     "rel_l2_error": e, "wall_s": info["wall_s"], "scheme": info["scheme"],
                     "max_shift": info["max_shift"], "dt_limit": info["dt_limit"], "overflow": info["overflow"],
                     "checked": i < len(kernels) and (kernel in CHECKED_KERNELS or kernel == p["kernel"])})
        if i >= len(kernels):
            continue
        fields[kernel] = w
        valid = info["finite"] and not info["overflow"]
        checks.append(Check(f"jvortex {kernel}: valid run (finite, no stencil overflow)", float(valid), 1.0,
                            "== 1", valid))
        if kernel in CHECKED_KERNELS or kernel == p["kernel"]:
            checks.append(Check(f"jvortex {kernel}: rel. L2 vorticity error at t={t_end:g}, {n}^2", e, e_cfd,
                                f"<= {FACTOR:g} x jax-cfd's ({FACTOR * e_cfd:.4g}) and <= {abs_tol:g}",
                                valid and e <= FACTOR * e_cfd and e <= abs_tol))
    fig_path = _figure(outdir, n, ref_n, t_end, ref, fields[p["kernel"]], cfd_w, p["kernel"], rows, abs_tol)
    notes = (f"{n}^2 periodic, nu={nu:g}, t={t_end:g}; reference jax-cfd {ref_n}^2 from the spectrally upsampled "
             f"{n}^2 field, truncated to {n}^2. jvortex: {p['scheme']}, Lagrangian CFL {p['cfl']:g}, "
             f"{p['remesh']} remeshing, max_shift {p['max_shift']}. Wall times on this machine, compile excluded.")
    return Validation(CASE.name, CITATION, checks, fig_path, rows, notes)


def _figure(outdir, n, ref_n, t_end, ref, jv_w, cfd_w, kernel, rows, abs_tol):
    grid = make_grid(n)
    fig, axes = figure(1, 4, figsize=(20, 4.6))
    vmax = float(np.abs(ref).max())
    vorticity_image(axes[0], grid, ref, f"jax-cfd {ref_n}² reference (at {n}²), t={t_end:g}", vmax)
    vorticity_image(axes[1], grid, jv_w, f"jvortex {kernel}, {n}²", vmax)
    im = vorticity_image(axes[2], grid, cfd_w, f"jax-cfd {n}²", vmax)
    fig.colorbar(im, ax=axes[:3].tolist(), shrink=0.8, label="vorticity")
    bars = [r for r in rows if r["n"] == n]
    labels = [r["solver"].replace("jvortex ", "") + (f"\n{r['scheme']}, ms {r['max_shift']}" if "scheme" in r else "")
              for r in bars]
    vals = [r["rel_l2_error"] for r in bars]
    colors = ["tab:gray" if r["solver"] == "jax-cfd" else "tab:blue" if r.get("checked") else "lightsteelblue"
              for r in bars]
    axes[3].bar(range(len(vals)), vals, color=colors)
    for i, v in enumerate(vals):
        axes[3].text(i, v, f"{v:.2%}", ha="center", va="bottom", fontsize=8)
    axes[3].axhline(abs_tol, color="r", ls="--", lw=1, label=f"absolute bound {abs_tol:g}")
    axes[3].set_xticks(range(len(vals)), labels, fontsize=8)
    axes[3].set(ylabel="relative L2 vorticity error",
                title=f"error vs {ref_n}² reference (pale: not checked)")
    axes[3].legend(fontsize=8)
    return save(fig, os.path.join(outdir, "decaying-turbulence.png"))


CASE = Case(
    name="decaying-turbulence",
    description="2-D decaying turbulence (jax-cfd random field), periodic; vs jax-cfd spectral solver",
    defaults={"n": 256, "nu": 1e-3, "t_end": 0.5, "kernel": "lambda42", "scheme": "rk4", "remesh": "stencil",
              "max_shift": 6, "cfl": 0.5, "seed": 0, "max_velocity": 7.0, "peak_wavenumber": 4.0},
    setup=setup,
    validate=validate,
)
