r"""Mosaic's 2-D drag task: optimise the inflow profile of a channel to lower a cylinder's drag.

    python examples/mosaic_drag.py                  # the task as Mosaic sets it (250 Adam iterations)
    python examples/mosaic_drag.py --quick          # 84-cell grid, 10 steps, 2 iterations (CI)
    python examples/mosaic_drag.py --iters 40 --lr 5e-3 --out /tmp/mosaic_out

**The task** (pasteurlabs/mosaic, ``optimization/drag_opt`` of the ``ns-grid``
problem, in the version whose settings are N = 32, ``domain_extent`` 1; read
from ``mosaic/benchmarks/problems/navier_stokes_grid/{config,physics,optimization}.py``
and the jax-cfd and PhiFlow tesseracts in ``mosaic/tesseracts/navier-stokes-grid/``):

* the unit square, periodic in x, no-slip walls at y = 0 and y = 1 (jax-cfd;
  PhiFlow runs this case fully periodic), a cylinder of radius 0.05 at
  (0.5, 0.5), :math:`\nu = 0.0025`, :math:`U_\mathrm{mean} = 0.5`
  (Re = U D/ν = 20), Δt = 0.02, 200 steps (two flow-throughs), N = 32 cells;
* the initial velocity is uniform, :math:`u = (U_\mathrm{mean}, 0)`;
* **"inflow profile"**: a vector :math:`p` of N values :math:`u_x(y_j)` at the
  cell centres. After every step the solvers overwrite :math:`u_x` on the
  x = 0 face column with :math:`p` and :math:`u_y` there with 0. In a channel
  periodic in x this is a forcing plane half a box upstream of the cylinder:
  it re-imposes the profile once per pass, and its mean sets the flow rate
  (a periodic pressure does not act on the mean flow);
* drag: the x force on the cylinder, pressure and viscous stress summed over
  the mask's staircase surface; PhiFlow (and the comment in the task's config)
  averages the fields over the **last half of the steps** (the tail window);
* objective :math:`L(p) = |\bar D(p)| + 50\,(\overline{p} - U_\mathrm{mean})^2`
  (the flow-rate penalty keeps the optimiser from emptying the channel);
* Adam, learning rate 5e-4, at most 250 iterations, patience 50 (stop after 50
  iterations without a lower loss), the profile clipped to
  :math:`[0, 3U_\mathrm{mean}]` after every update, starting from the flat
  profile :math:`p_j = U_\mathrm{mean}`; an L-BFGS variant runs 50 iterations;
* reported: the drag at every iteration and
  ``drag_reduction_pct`` :math:`= 100(|D_0| - |D_\mathrm{last}|)/|D_0|`.

What other solvers report: Mosaic's results page for this setting
(``docs/results_ns_grid.qmd``, auto-generated 2026-10-13) lists the final drag
within the 250-iteration budget, with no solver converged: XLB −4.78e-2,
PICT −1.77e-2, PhiFlow −7.09e-4 (force per unit density and depth, as here).
It does not list the initial drags or the reduction in per cent. The later
Mosaic task moved to the DFG 2D-1 channel (``navier_stokes_grid/cylinder.py``);
for that one the project page says five solvers lower the drag to 0.52–0.54 of
its starting value (from a re-run made for an animation, not the paper's data).
The first is this task on other grids with other solvers and drag measures;
the second is another task. Both comparisons are qualitative.

**Our setup and how it differs** (say so before comparing numbers):

* The channel is a periodic box, x ∈ [0, 1), y ∈ [−w, 1 + w), with one
  :class:`~jvortex.bodies.motions.Fixed` wall body (a :class:`~jvortex.bodies.shapes.Box`
  ``wall`` cells thick, across the periodic y edge, so that it is both walls)
  and the cylinder a :class:`~jvortex.bodies.motions.Fixed` circle. **No-slip is
  penalized** (Brinkman, λ = 1e8), not exact: the walls and the cylinder are
  porous regions where the velocity is driven to zero, with
  ``mask_shift = 2/3`` (the README's setting for confined flows: it puts the
  no-slip surface on average at the true surface). Mosaic's solvers use a
  staircase mask of cells (radius 1.6 cells at N = 32).
* **Resolution**: jvortex refuses a body with fewer than 8 grid points
  across, so the grid needs more than 80 cells per unit (at 80, D/h = 8 sits
  on the limit and float64 round-off refuses it); the default is 96
  (D/h = 9.6) against Mosaic's 32 (D/h = 3.2). Our drag is therefore not
  Mosaic's number, only the same task.
* **The forcing plane** is a penalized strip, :math:`|x| < 2h` with a smooth
  edge, where each step drives the velocity towards :math:`(p(y), 0)` by one
  implicit Brinkman update (:func:`jvortex.bodies.penalization.penalized_velocity`,
  vorticity :math:`\omega \mathrel{+}= \nabla\times(u_\lambda - u)`), with
  :math:`p(y)` the linear interpolant of the N samples. One update removes
  only the solenoidal part of the difference, so the strip relaxes towards the
  profile over a few steps rather than overwriting it (Mosaic's override is
  exact on one face and leaves a divergence the next projection removes).
* **The flow rate** is imposed exactly: in a periodic box the box-mean velocity
  is :math:`U_\infty`, so with :math:`U_\infty = \overline{p}/L_y` the flux
  through the channel is :math:`\overline{p}` at every step, where Mosaic's
  flux follows :math:`\overline{p}` as the override drives it. The penalty
  term is kept as Mosaic has it; with it the optimiser sees the same objective.
* **Drag** is the penalization's momentum-exchange force on the cylinder
  (:mod:`jvortex.bodies.penalization`, validated against Koumoutsakos & Leonard and
  the DFG 2D-1 benchmark in the README), averaged over the last half of the
  steps, rather than a staircase surface integral of the averaged fields.
* The flow starts, as Mosaic's, from the uniform flow :math:`\omega = 0`
  (velocity :math:`U_\infty` everywhere, in the bodies too); the first step's
  penalization makes the no-slip sheets, as Mosaic's first step zeroes the
  obstacle.
* **Time integration**: explicit Euler transport (``scheme="euler"``, first
  order, as the forward-Euler and semi-Lagrangian schemes of Mosaic's
  solvers), because its reverse mode compiles in half the time of RK2's
  (``--quick``, side by side on 2 shared cores: first evaluation 11.5 s
  against 22.2 s, the whole run 14.0 s of CPU time against 22.4 s). Forward
  runs at
  h = 1/96 to t = 4 (drag averaged over t > 2): RK2 lowers the drag by 1.0 %
  with the flat profile (0.03626 against 0.03664), by 0.7 % with a profile
  dipped at the centre (:math:`0.5 + 0.3\cos 2\pi y`) and by 1.3 % with a
  bumped one (:math:`0.5 - 0.3\cos 2\pi y`); the resolution matters more:
  at h = 1/128 the three drags fall by 5.9 %, 2.7 % and 7.4 %, so a drag
  reduction in per cent is good to about 2 points.
* Gradients: reverse mode through ``lax.scan`` with ``jax.checkpoint`` every
  ``segment`` steps, float32, scatter remeshing (on this grid a step's reverse
  pass costs 1.2 times its forward with scatter remeshing, 9–50 times with
  the stencil form at ``max_shift`` 1–3). The gradient agrees with central
  differences of the loss to 4 digits (two profile entries, step 1e-2, RK2,
  checked while building this example).

**Measured** (float32, 2 CPU cores shared with other jobs, load ~10):

* Mosaic's optimiser settings (Adam, lr 5e-4, 250 iterations): the drag falls
  from 0.03664 (C_D = 2F/(U²D) = 2.93) to 0.02622 (C_D 2.10), **−28.5 %**,
  not converged: it falls linearly to the end, because Adam moves each profile
  entry by about the learning rate per iteration (at most 0.125 in 250), and
  the profile ends at 0.375 around the cylinder's height and 0.625 near the
  walls; 1,037 s (4.1 s per iteration, 18 s for the first with compilation).
* lr 5e-3, 100 iterations: 0.00993, −72.9 %, still falling (320 s).
* lr 1e-2, 250 iterations: :math:`|D| < 10^{-3}` after 131 iterations, then
  Adam hovers about :math:`D = 0` (the objective has a kink there); final
  drag −9.4e-6 (−99.97 %), flow rate 0.4987. The optimum it finds is trivial:
  a band of nearly still fluid, :math:`p \approx 0` for 0.34 < y < 0.66, around
  the cylinder and the whole flow near the walls (693 s).

Mosaic's solvers also end near or below zero drag (−4.78e-2, −1.77e-2 and
−7.09e-4 above) at their learning rate, which in our solver gets 28.5 % of
the way; with different grids, masks and drag measures, the numbers are not
comparable beyond that.

Outputs in ``--out`` (default ``runs/mosaic_drag``, which git ignores): ``mosaic_drag.json`` (the
summary below), ``mosaic_drag_history.png`` (drag and loss per iteration),
``mosaic_drag_profile.png`` (initial and optimised profiles) and
``mosaic_drag_vorticity.png`` (the flow at the last step for both).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax

import jvortex as jv
from jvortex.bodies.levelset import heaviside
from jvortex.bodies.penalization import penalized_velocity
from jvortex.bodies.shapes import Box, Circle

# Mosaic's settings for the task (ns-grid, optimization/drag_opt)
MOSAIC = {
    "u_mean": 0.5,
    "nu": 0.0025,
    "dt": 0.02,
    "steps": 200,
    "radius": 0.05,
    "centre": (0.5, 0.5),
    "n_profile": 32,
    "flow_penalty": 50.0,
    "lr": 5e-4,
    "iters": 250,
    "patience": 50,
    "clip_max": 3.0,  # in units of u_mean
    "tail": 0.5,  # the averaged fraction of the steps
}
FULL = {"resolution": 96, "wall": 8, "segment": 20, "scheme": "euler", "remesh": "scatter"}
QUICK = {"resolution": 84, "wall": 8, "segment": 10, "steps": 10, "iters": 2, "scheme": "euler", "remesh": "scatter"}
LAMBDA = 1e8  # penalization of the walls and the cylinder
STRIP_LAMBDA_DT = 1e6  # lambda * dt of the forcing strip


@dataclasses.dataclass(frozen=True)
class Channel:
    r"""The periodic channel with its walls, the cylinder and the forcing strip.

    ``config``, ``params`` (walls and cylinder; ``u_inf`` is replaced per
    profile) and ``state`` (the uniform flow, :math:`\omega = 0`) are the
    solver's; ``strip`` is the forcing strip's mask on the grid, ``y`` the
    grid's y nodes, ``y_profile`` the heights of the profile samples and
    ``box_height`` :math:`L_y`.
    """

    config: jv.Config
    params: jv.Params
    state: jv.State
    strip: np.ndarray
    y: np.ndarray
    y_profile: np.ndarray
    box_height: float
    u_mean: float
    radius: float


def _check(name, value, ok, allowed):
    if not ok:
        raise ValueError(f"{name}={value!r}: {allowed}")


def make_channel(resolution: int = 96, wall: int = 8, n_profile: int = 32, u_mean: float = 0.5,
                 nu: float = 0.0025, dt: float = 0.02, radius: float = 0.05, centre=(0.5, 0.5),
                 strip_half_width: float = 2.0, mask_shift: float = 2 / 3, remesh: str = "scatter",
                 scheme: str = "euler", dtype=jnp.float32) -> Channel:
    """Build the channel (see the module docstring) with ``resolution`` cells per unit length.

    ``wall`` is the walls' thickness in cells; ``strip_half_width`` the forcing
    strip's half width in cells.

    Raises:
      ValueError: for a resolution of 80 or less (8 or fewer grid points across
        the cylinder; jvortex refuses it), a wall thinner than 4 cells, fewer
        than 2 profile samples, non-positive physical parameters, or a
        cylinder that does not fit between the walls.
    """
    _check("resolution", resolution, isinstance(resolution, int) and resolution >= 1,
           "must be a positive integer (cells per unit length)")
    _check("wall", wall, isinstance(wall, int) and wall >= 4, "must be an integer >= 4 (the walls' thickness in cells)")
    _check("n_profile", n_profile, isinstance(n_profile, int) and n_profile >= 2, "must be an integer >= 2")
    for name, v in (("u_mean", u_mean), ("nu", nu), ("dt", dt), ("radius", radius),
                    ("strip_half_width", strip_half_width)):
        _check(name, v, math.isfinite(v) and v > 0, "must be finite and > 0")
    cx, cy = (float(c) for c in centre)
    _check("centre", centre, 0 <= cx < 1 and radius < cy < 1 - radius,
           "the cylinder must lie inside the channel, 0 <= x < 1 and radius < y < 1 - radius")
    h = 1.0 / resolution
    w = wall * h
    ny = resolution + 2 * wall
    grid = jv.Grid((resolution, ny), (0.0, -w), (1.0, -w + ny * h), "periodic")
    config = jv.Config(grid, mask_shift=mask_shift, remesh=remesh, scheme=scheme)
    walls = jv.Body(Box((1.0, w)), jv.Fixed(jnp.array([0.5, 1.0 + w])))  # one slab: both walls, across the y edge
    cylinder = jv.Body(Circle(jnp.asarray(radius)), jv.Fixed(jnp.array([cx, cy])))
    box_height = ny * h
    params = jv.make_params(nu, dt, (u_mean / box_height, 0.0), bodies=(walls, cylinder), lam=LAMBDA, dtype=dtype)
    # Mosaic's initial condition: the uniform flow everywhere; the first step's penalization makes the sheets
    state = jv.init_state(config, jnp.zeros(grid.shape, dtype), bodies=params.bodies)  # checks the bodies fit
    X, Y = grid.mesh()
    x_near = X - np.round(X)  # nearest image of the plane x = 0
    eps = config.smoothing * h
    chi_x = np.asarray(heaviside(jnp.asarray(strip_half_width * h - np.abs(x_near)), eps))
    chi_y = np.asarray(heaviside(jnp.asarray(np.minimum(Y, 1.0 - Y)), eps))  # the fluid between the walls
    strip = (chi_x * chi_y).astype(np.dtype(dtype))
    y_profile = (np.arange(n_profile) + 0.5) / n_profile
    return Channel(config, params, state, strip, np.asarray(grid.axes()[1]), y_profile, box_height, u_mean, radius)


def make_drag(channel: Channel, n_steps: int, tail: float = 0.5, segment: int = 20):
    r"""Return the pure ``drag(profile) -> (D, aux)``: the tail-averaged drag of ``profile``.

    ``D`` is the mean x force on the cylinder over the last ``tail`` of the
    ``n_steps`` steps; ``aux`` holds the force history ``(n_steps, 2)``, the
    flow rate :math:`\overline{p}`, the final vorticity and the stencil
    overflow flag. Every step first applies the forcing strip, then the
    solver's step; with ``segment < n_steps`` reverse mode stores one state per
    ``segment`` steps (``jax.checkpoint``).
    """
    n_steps, segment = int(n_steps), int(segment)
    _check("n_steps", n_steps, n_steps >= 2, "must be an integer >= 2")
    _check("segment", segment, segment >= 1 and n_steps % segment == 0, f"must be >= 1 and divide n_steps={n_steps}")
    _check("tail", tail, 0 < tail <= 1, "must be in (0, 1] (the averaged fraction of the steps)")
    config = channel.config
    step = jv.make_step(config)
    velocity = jv.make_velocity_solver(config.grid)
    curl = jv.make_curl(config.grid)
    strip = jnp.asarray(channel.strip)
    y = jnp.asarray(channel.y, strip.dtype)
    yp = jnp.asarray(channel.y_profile, strip.dtype)
    n_tail = max(1, int(round(tail * n_steps)))
    shape = config.grid.shape

    def drag(profile):
        profile = jnp.asarray(profile, strip.dtype)
        target_x = jnp.broadcast_to(jnp.interp(y, yp, profile)[None, :], shape)
        target = jnp.stack([target_x, jnp.zeros_like(target_x)])
        u_inf = jnp.stack([jnp.mean(profile) / channel.box_height, jnp.zeros((), strip.dtype)])
        params = dataclasses.replace(channel.params, u_inf=u_inf)
        ldt = jnp.asarray(STRIP_LAMBDA_DT, strip.dtype)

        def one(s, _):
            u = velocity(s.omega) + u_inf[:, None, None]
            u_f = penalized_velocity(u, [strip], [target], ldt)
            s = step(dataclasses.replace(s, omega=s.omega + curl(u_f - u)), params)
            return s, s.forces[1]

        if segment == n_steps:  # one segment: a plain scan (cheaper to compile)
            final, forces = jax.lax.scan(one, channel.state, None, length=n_steps)
        else:
            @jax.checkpoint
            def seg(s):
                return jax.lax.scan(one, s, None, length=segment)

            final, forces = jax.lax.scan(lambda s, _: seg(s), channel.state, None, length=n_steps // segment)
            forces = forces.reshape(n_steps, 2)
        d = jnp.mean(forces[-n_tail:, 0])
        return d, {"force": forces, "flow_rate": jnp.mean(profile), "omega": final.omega,
                   "overflow": final.overflow}

    return drag


def optimise(channel: Channel, n_steps: int, iters: int, lr: float, patience: int, flow_penalty: float,
             clip_max: float, tail: float = 0.5, segment: int = 20, log=print) -> dict:
    """Adam on Mosaic's objective, as Mosaic runs it (see the module docstring).

    Returns the per-iteration drags, losses, flow rates and gradient norms (of
    the iterate evaluated at each iteration, before its update), the initial
    and final profiles, the final iterate's drag, the fields at the first and
    last evaluation, and wall times (``compile_s``: the first evaluation).
    """
    _check("iters", iters, isinstance(iters, int) and iters >= 1, "must be an integer >= 1")
    _check("lr", lr, math.isfinite(lr) and lr > 0, "must be finite and > 0")
    _check("patience", patience, isinstance(patience, int) and patience >= 1, "must be an integer >= 1")
    drag = make_drag(channel, n_steps, tail, segment)
    u_mean = channel.u_mean

    def loss(p):
        d, aux = drag(p)
        return jnp.abs(d) + flow_penalty * (jnp.mean(p) - u_mean) ** 2, (d, aux)

    value_and_grad = jax.jit(jax.value_and_grad(loss, has_aux=True))
    p = jnp.full(channel.y_profile.shape, u_mean, jnp.float32)
    p0 = p
    opt = optax.adam(lr)
    opt_state = opt.init(p)
    out = {"drags": [], "losses": [], "flow_rates": [], "grad_norms": [], "elapsed_s": [], "overflow": False}
    best, no_improve, t0 = math.inf, 0, time.perf_counter()
    first_aux = None
    for i in range(iters):
        (lv, (d, aux)), g = value_and_grad(p)
        lv, d = float(lv), float(d)
        if not (math.isfinite(lv) and bool(jnp.all(jnp.isfinite(g)))):
            raise FloatingPointError(f"the loss or its gradient is not finite at iteration {i} (loss {lv})")
        if i == 0:
            out["compile_s"] = time.perf_counter() - t0
            first_aux = aux
        out["drags"].append(d), out["losses"].append(lv), out["flow_rates"].append(float(aux["flow_rate"]))
        out["grad_norms"].append(float(jnp.linalg.norm(g))), out["elapsed_s"].append(time.perf_counter() - t0)
        out["overflow"] |= bool(aux["overflow"])
        updates, opt_state = opt.update(g, opt_state)
        p = jnp.clip(optax.apply_updates(p, updates), 0.0, clip_max * u_mean)
        if lv < best:
            best, no_improve = lv, 0
        else:
            no_improve += 1
        if log and (i % 10 == 0 or i == iters - 1):
            log(f"iter {i:4d}  loss {lv:.6f}  drag {d:.6f}  flow rate {out['flow_rates'][-1]:.4f}  "
                f"|grad| {out['grad_norms'][-1]:.3e}  {out['elapsed_s'][-1]:.1f} s")
        if no_improve >= patience:
            break
    (lv, (d, aux)), _ = value_and_grad(p)  # the final iterate
    out.update({"iterations": len(out["drags"]), "stopped_by_patience": no_improve >= patience,
                "final_iterate_drag": float(d), "final_iterate_loss": float(lv),
                "final_iterate_flow_rate": float(aux["flow_rate"]), "profile_initial": np.asarray(p0),
                "profile_final": np.asarray(p), "omega_initial": np.asarray(first_aux["omega"]),
                "omega_final": np.asarray(aux["omega"]), "force_initial": np.asarray(first_aux["force"]),
                "force_final": np.asarray(aux["force"]), "wall_s": time.perf_counter() - t0})
    out["overflow"] |= bool(aux["overflow"])
    return out


def summarise(res: dict, channel: Channel, settings: dict) -> dict:
    """The JSON summary: drags, Mosaic's reduction formula, C_D, iterations, wall times."""
    d0 = res["drags"][0]
    d_last = res["drags"][-1]
    d_fin = res["final_iterate_drag"]
    cd = 2.0 / (channel.u_mean**2 * 2 * channel.radius)  # C_D = 2 F / (U^2 D)
    return {
        "task": "Mosaic ns-grid optimization/drag_opt (unit square, periodic in x, N=32 version)",
        "settings": settings,
        "initial_drag": d0,
        "final_drag": d_fin,
        "last_evaluated_drag": d_last,
        "best_drag_abs": min(abs(v) for v in res["drags"] + [d_fin]),
        "drag_reduction_pct": 100.0 * (abs(d0) - abs(d_fin)) / abs(d0),
        "drag_reduction_pct_mosaic_formula": (100.0 * (abs(d0) - abs(d_last)) / abs(d0)
                                              if len(res["drags"]) > 1 else 0.0),
        "initial_cd": d0 * cd,
        "final_cd": d_fin * cd,
        "initial_loss": res["losses"][0],
        "final_loss": res["final_iterate_loss"],
        "final_flow_rate": res["final_iterate_flow_rate"],
        "iterations": res["iterations"],
        "stopped_by_patience": res["stopped_by_patience"],
        "compile_s": res["compile_s"],
        "wall_s": res["wall_s"],
        "stencil_overflow": res["overflow"],
        "drags": res["drags"],
        "losses": res["losses"],
        "flow_rates": res["flow_rates"],
        "grad_norms": res["grad_norms"],
        "profile_initial": np.asarray(res["profile_initial"]).tolist(),
        "profile_final": np.asarray(res["profile_final"]).tolist(),
        "mosaic_reported": {"source": "pasteurlabs/mosaic docs/results_ns_grid.qmd (auto-generated 2026-10-13), "
                                      "final drag after 250 Adam iterations, none converged",
                            "final_drag": {"XLB": -4.78e-2, "PICT": -1.77e-2, "PhiFlow": -7.09e-4}},
    }


def plot(res: dict, channel: Channel, summary: dict, out: str) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    it = np.arange(len(res["drags"]))
    ax[0].plot(it, res["drags"], "o-" if len(it) < 20 else "-", label="tail-averaged drag")
    ax[0].axhline(0, color="0.7", lw=0.8)
    ax[0].set(xlabel="Adam iteration", ylabel="drag (force per unit density)",
              title=f"drag {summary['initial_drag']:.4g} -> {summary['final_drag']:.4g} "
                    f"({summary['drag_reduction_pct']:.1f} %)")
    ax[1].semilogy(it, res["losses"], "o-" if len(it) < 20 else "-")
    ax[1].set(xlabel="Adam iteration", ylabel="loss |D| + 50 (mean p - U)^2", title="objective")
    fig.tight_layout()
    paths.append(os.path.join(out, "mosaic_drag_history.png"))
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(4.5, 5))
    ax.plot(res["profile_initial"], channel.y_profile, "--", color="0.5", label="initial (flat)")
    ax.plot(res["profile_final"], channel.y_profile, "o-", ms=3, label=f"after {summary['iterations']} iterations")
    ax.axhspan(0.5 - channel.radius, 0.5 + channel.radius, color="0.9", zorder=0, label="cylinder")
    ax.set(xlabel="u_x at the forcing plane", ylabel="y", ylim=(0, 1), title="inflow profile")
    ax.legend(fontsize=8)
    fig.tight_layout()
    paths.append(os.path.join(out, "mosaic_drag_profile.png"))
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)

    grid = channel.config.grid
    X, Y = grid.mesh()
    fig, ax = plt.subplots(1, 2, figsize=(11, 5))
    vmax = float(np.percentile(np.abs(res["omega_initial"]), 99)) or 1.0
    for a, key, title in ((ax[0], "omega_initial", "flat profile"), (ax[1], "omega_final", "optimised profile")):
        a.pcolormesh(X, Y, res[key], cmap="RdBu_r", vmin=-vmax, vmax=vmax, shading="auto")
        a.add_patch(plt.Circle((0.5, 0.5), channel.radius, fill=False, color="k", lw=0.8))
        a.axhline(0, color="k", lw=0.8), a.axhline(1, color="k", lw=0.8)
        a.set(aspect="equal", title=f"vorticity at the last step, {title}", xlabel="x", ylabel="y")
    fig.tight_layout()
    paths.append(os.path.join(out, "mosaic_drag_vorticity.png"))
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="84-cell grid, 10 steps, 2 iterations (CI)")
    ap.add_argument("--out", default="runs/mosaic_drag", help="output folder (default: runs/mosaic_drag)")
    ap.add_argument("--resolution", type=int, help="cells per unit length (> 80; default 96, quick 84)")
    ap.add_argument("--steps", type=int, help="time steps per evaluation (default Mosaic's 200)")
    ap.add_argument("--iters", type=int, help="Adam iterations at most (default Mosaic's 250)")
    ap.add_argument("--lr", type=float, default=MOSAIC["lr"], help="Adam learning rate (default Mosaic's 5e-4)")
    ap.add_argument("--patience", type=int, default=MOSAIC["patience"])
    ap.add_argument("--segment", type=int, help="steps per checkpointed segment")
    ap.add_argument("--scheme", help="time integrator (default euler)")
    ap.add_argument("--remesh", help="remeshing: scatter (default) or stencil")
    args = ap.parse_args(argv)
    base = dict(MOSAIC, **(QUICK if args.quick else FULL))
    for key in ("resolution", "steps", "iters", "segment", "scheme", "remesh"):
        if getattr(args, key) is not None:
            base[key] = getattr(args, key)
    base["lr"], base["patience"] = args.lr, args.patience
    os.makedirs(args.out, exist_ok=True)
    channel = make_channel(base["resolution"], base["wall"], base["n_profile"], base["u_mean"], base["nu"],
                           base["dt"], base["radius"], base["centre"], remesh=base["remesh"], scheme=base["scheme"])
    grid = channel.config.grid
    print(f"channel: grid {grid.shape}, h = 1/{base['resolution']}, "
          f"D/h = {2 * base['radius'] * base['resolution']:.1f}, "
          f"{base['steps']} steps of {base['dt']}, Re = {base['u_mean'] * 2 * base['radius'] / base['nu']:.0f}")
    res = optimise(channel, base["steps"], base["iters"], base["lr"], base["patience"], base["flow_penalty"],
                   base["clip_max"], base["tail"], base["segment"])
    settings = {k: (list(v) if isinstance(v, tuple) else v) for k, v in base.items()}
    settings.update({"grid": list(grid.shape), "mask_shift": channel.config.mask_shift,
                     "remesh": channel.config.remesh, "backend": jax.default_backend(),
                     "dtype": str(jnp.asarray(channel.state.omega).dtype)})
    summary = summarise(res, channel, settings)
    summary["figures"] = plot(res, channel, summary, args.out)
    path = os.path.join(args.out, "mosaic_drag.json")
    with open(path, "w") as f:
        json.dump(summary, f, indent=1)
    print(f"initial drag {summary['initial_drag']:.6g} (C_D {summary['initial_cd']:.4g}), final drag "
          f"{summary['final_drag']:.6g} (C_D {summary['final_cd']:.4g}): "
          f"reduction {summary['drag_reduction_pct']:.2f} % "
          f"in {summary['iterations']} iterations, flow rate {summary['final_flow_rate']:.4f}; "
          f"{summary['wall_s']:.1f} s (first evaluation with compilation {summary['compile_s']:.1f} s)")
    print(f"summary: {path}")
    return summary


if __name__ == "__main__":
    main(sys.argv[1:])
