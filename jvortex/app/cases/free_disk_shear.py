r"""A neutrally buoyant free disc in plane Couette flow: it co-rotates at half the vorticity.

Setup: a periodic channel, ``length`` long and ``height`` wide between two
walls that slide at :math:`\pm U` (:class:`~jvortex.bodies.motions.Sliding` bodies
spanning the periodic x axis; the two walls overlap across the periodic y
edge, where the velocity turns from :math:`+U` to :math:`-U` inside the
walls). Shear rate :math:`\dot\gamma = 2U/H`; disc of diameter ``d`` at
height ``y0``, released at rest with the density of the fluid; particle
Reynolds number :math:`Re_p = \dot\gamma a^2/\nu` (``re_p``, :math:`a = d/2`).

Reference: in Stokes flow a torque-free circular cylinder in simple shear
rotates at :math:`\Omega = -\dot\gamma/2`, half the flow's vorticity (Jeffery
1922, Proc. R. Soc. A 102, 161-179, for a circle; :math:`\dot\gamma` is measured
from the flow's mean profile, as the walls slip by a few per cent; the small-Re correction is
:math:`O(Re_p^{3/2})` for a sphere and negligible at ``re_p = 0.1``). A
confined disc (:math:`d/H = 1/8`) in Couette flow rotates slower by a few
per mille (Ding & Aidun 2000, J. Fluid Mech. 423, 317-344). Tolerance 3 %.
The disc's velocity must also be the local flow velocity, :math:`\dot\gamma y_0`.
"""

from __future__ import annotations

import os

import jax.numpy as jnp
import numpy as np

from jvortex import solver
from jvortex.app.cases.base import Case, Check, Setup, Validation, steps_for
from jvortex.app.plotting import bodies_now, figure, plot_trajectories, save
from jvortex.app.runner import run_setup
from jvortex.bodies.motions import Body, Free, Sliding
from jvortex.bodies.shapes import Box, Circle
from jvortex.core.grid import Grid

CITATION = ("Jeffery (1922), Proc. R. Soc. A 102, 161-179 (Stokes limit: Omega = -gamma_dot / 2); "
            "Ding & Aidun (2000), J. Fluid Mech. 423, 317-344")
TOLERANCE = 0.03

DEFAULTS = {"d": 1.0, "length": 8.0, "height": 8.0, "u_wall": 1.0, "re_p": 0.1, "y0": 1.0, "resolution": 16,
            "wall": 32, "overlap": 8, "t_end": 20.0, "cfl": 0.8, "lam": 1e8, "n_saves": 10}
FULL = {}
QUICK = {"t_end": 4.0}


def shear_rate(p) -> float:
    r"""The nominal shear rate :math:`\dot\gamma = 2U/H` of walls sliding at :math:`\pm U` a distance
    :math:`H` apart.
    """
    return 2 * p["u_wall"] / p["height"]


def setup(p) -> Setup:
    r"""A free, neutrally buoyant disc at :math:`(L/2, y_0)` between two walls sliding at :math:`\pm U`
    on a periodic grid with :math:`h = d/\text{resolution}`; :math:`\nu = \dot\gamma a^2/Re_p`.

    The initial vorticity is :math:`\omega = -\partial_y u` (central differences) of the Couette
    profile :math:`u = \mathrm{clip}(\dot\gamma y, -U, U)`, which turns linearly from :math:`+U` to
    :math:`-U` inside the walls' overlap across the periodic y edge; the bodies are then enforced with
    10 penalization updates (:func:`jvortex.solver.enforce_bodies`). The step is at most
    :math:`c\,h/U` (``cfl`` = c), shortened to end on ``t_end``.
    """
    h = p["d"] / p["resolution"]
    w, o = p["wall"] * h, p["overlap"] * h
    H, L = p["height"], p["length"]
    ny, nx = int(round((H + 2 * w) / h)), int(round(L / h))
    grid = Grid((nx, ny), (0.0, -H / 2 - w), (nx * h, -H / 2 - w + ny * h), "periodic")
    config = solver.Config(grid)
    half = (w + o) / 2
    walls = [Body(Box((L, half)), Sliding(jnp.array([L / 2, -H / 2 - half]), jnp.array([-p["u_wall"], 0.0]))),
             Body(Box((L, half)), Sliding(jnp.array([L / 2, H / 2 + half]), jnp.array([p["u_wall"], 0.0])))]
    disc = Body(Circle(jnp.asarray(p["d"] / 2)), Free(jnp.array([L / 2, p["y0"]])))
    g = shear_rate(p)
    nu = g * (p["d"] / 2) ** 2 / p["re_p"]
    dt_max = p["cfl"] * h / p["u_wall"]
    n_steps, save_every, dt = steps_for(p["t_end"], dt_max, n_saves=p["n_saves"])
    params = solver.make_params(nu, dt, bodies=walls + [disc], lam=p["lam"])
    # the Couette profile, and inside the walls' overlap the turn from +U to -U: omega = -du/dy
    y = grid.axes()[1]
    u = np.clip(g * y, -p["u_wall"], p["u_wall"])
    seam = y > H / 2 + w - o
    u[seam] = p["u_wall"] * (1 - 2 * (y[seam] - (H / 2 + w - o)) / (2 * o))
    low = y < -H / 2 - w + o
    u[low] = -p["u_wall"] * (1 - 2 * ((-H / 2 - w + o) - y[low]) / (2 * o))
    omega_y = -(np.roll(u, -1) - np.roll(u, 1)) / (2 * h)
    omega = np.broadcast_to(omega_y, grid.shape).astype(np.float32).copy()
    state = solver.init_state(config, omega, bodies=params.bodies)
    state = solver.enforce_bodies(config, state, params, iterations=10)
    return Setup(config, state, params, n_steps, save_every, {"vmax": 2 * g})


def validate(quick: bool = False, outdir: str = "validation") -> Validation:
    r"""Rotation and translation of the disc against the Stokes limit (Jeffery 1922).

    The shear rate :math:`\dot\gamma` is measured from the final flow: the slope of the mean
    :math:`u_x` over :math:`|y| < H/4` in the columns farthest from the disc. Over the last quarter of
    the run, :math:`\Omega/\dot\gamma` must be within 3 % of :math:`-1/2` and :math:`V_x/(\dot\gamma y)`
    within 3 % of 1. Draws ``<outdir>/free-disk-shear.png`` and ``free-disk-shear-vorticity.png``.
    """
    p = CASE.params(QUICK if quick else FULL)
    s = setup(p)
    state, hist = run_setup(s, progress=False, desc="free disc in shear")
    t = np.asarray(hist["series"]["t"])
    W = np.asarray(hist["series"]["angular_velocity"])[:, 2]
    X = np.asarray(hist["series"]["position"])[:, 2]
    V = np.asarray(hist["series"]["velocity"])[:, 2]
    # the shear rate the disc sees: the mean profile's slope over |y| < H/4 in the column farthest from the
    # disc (the walls slip by a few per cent of U, so it is below the nominal 2U/H)
    from jvortex.solver import operators

    u = np.asarray(operators(s.config).velocity(state.omega))[0]
    yy = s.config.grid.axes()[1]
    band = np.abs(yy) < p["height"] / 4
    g = float(np.polyfit(yy[band], u[:4, band].mean(0), 1)[0])
    last = t >= t[-1] - 0.25 * t[-1]
    ratio = float(np.mean(W[last]) / g)
    v_ratio = float(np.mean(V[last, 0]) / (g * np.mean(X[last, 1])))
    checks = [Check(f"rotation rate Omega / gamma_dot (Re_p = {p['re_p']})", ratio, -0.5, f"within {TOLERANCE:.0%}",
                    abs(ratio / -0.5 - 1) <= TOLERANCE),
              Check("translation V_x / (gamma_dot y)", v_ratio, 1.0, f"within {TOLERANCE:.0%}",
                    abs(v_ratio - 1) <= TOLERANCE)]
    rows = [{"resolution": p["resolution"], "re_p": p["re_p"], "dt": float(s.params.dt), "steps": int(state.step),
             "gamma_dot_measured": round(g, 4), "gamma_dot_nominal": round(shear_rate(p), 4),
             "Omega_over_gamma": round(ratio, 4), "y_end": round(float(X[-1, 1]), 4),
             "wall_time_s": round(hist["wall_time"], 1)}]
    fig, axes = figure(1, 2, figsize=(12, 4))
    axes[0].plot(t, W / g, label="jvortex")
    axes[0].axhspan(-0.5 * (1 + TOLERANCE), -0.5 * (1 - TOLERANCE), color="0.85", zorder=0, label="-1/2 +- 3 % (Stokes)")
    axes[0].set(xlabel="t", ylabel="Omega / gamma_dot", title="free disc in Couette flow", ylim=(-0.7, 0.1))
    axes[0].legend(fontsize=8)
    axes[1].plot(t, X[:, 1])
    axes[1].set(xlabel="t", ylabel="y of the disc", title="lateral position")
    fig_path = save(fig, os.path.join(outdir, "free-disk-shear.png"))
    plot_trajectories(s.config.grid, state.omega, hist["series"], bodies_now(s.params, state),
                      os.path.join(outdir, "free-disk-shear-vorticity.png"), f"t = {float(state.t):.1f}",
                      vmax=s.extras["vmax"])
    return Validation("free-disk-shear", CITATION, checks, fig_path, rows)


CASE = Case(
    name="free-disk-shear",
    description="a neutrally buoyant free disc in plane Couette flow (rotation at half the vorticity)",
    defaults=DEFAULTS,
    setup=setup,
    validate=validate,
)
