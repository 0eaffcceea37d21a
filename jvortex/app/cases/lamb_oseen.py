r"""Lamb-Oseen vortex (2-D, unbounded): an exact viscous solution in free space.

.. math::
   \omega = \frac{\Gamma}{4\pi\nu(t + t_0)} e^{-r^2/(4\nu(t+t_0))}, \qquad
   u_\theta = \frac{\Gamma}{2\pi r}\Big(1 - e^{-r^2/(4\nu(t+t_0))}\Big)

(Oseen 1912; Lamb 1932). Checks the unbounded Biot-Savart solver against the
exact velocity profile, and the whole step (transport, remeshing,
finite-difference diffusion on unbounded axes) against the exact decay.

The single vortex is a steady Euler flow: its own velocity does not move its
vorticity, so a step that transports the particles with zero or reversed
velocity passes both checks. A third check is a vortex pair, Lamb-Oseen
vortices of circulation :math:`\pm\Gamma` a distance :math:`b` apart, which
moves by its own induced velocity at the point-vortex speed
:math:`U = \Gamma/(2\pi b)` (Helmholtz 1858; Lamb 1932, Hydrodynamics, ch. VII) up to a finite-core
correction of order :math:`(a/b)^4` (core radius :math:`a`): the
displacement of its vorticity centroid after :math:`T` must be
:math:`UT` within 1 %. Zero velocity leaves it in place, reversed velocity
moves it backwards.
"""

from __future__ import annotations

import math
import os

import jax.numpy as jnp
import numpy as np

from jvortex import solver
from jvortex.app.cases.base import Case, Check, Setup, Validation, steps_for
from jvortex.app.plotting import figure, save
from jvortex.core.grid import Grid

CITATION = "C. W. Oseen (1912), Ark. Mat. Astron. Fys. 7; H. Lamb (1932), Hydrodynamics, 6th ed., §334a (exact solution)."

# Tolerances (relative L2): the order-6 regularised Green's function at 128^2
# (eps = 2h, core radius 0.2 = 8.5 h) gives the velocity to ~1e-4; the step's
# error after t = 1 is dominated by the second-order finite-difference
# diffusion and M4' remeshing, ~1e-3.
TOL_VELOCITY = 1e-3
TOL_DECAY = 1e-2

# The vortex pair: +Gamma at (0, b/2), -Gamma at (0, -b/2), core radius a = 2 sqrt(nu t0) = 0.2, nearly inviscid
# (nu = 1e-3, so the cores hardly grow and little vorticity diffuses across the midline), run to T = 2 (the pair
# moves 0.21 = 4.5 h at 64^2). Measured (float32, RK2, M4'): centroid displacement / (U T) = 0.9967 at 64^2 and
# at 128^2: the deficit is the cores' adjustment to the other vortex's strain, not resolution; it scales as
# (a/b)^4 (1.75 % at b = 1.0 and 4.7 % at b = 0.8). Tolerance 1 %: three times the finite-core deficit.
PAIR = {"gamma": 1.0, "separation": 1.5, "nu": 1e-3, "t0": 10.0, "t_end": 2.0}
TOL_PAIR = 0.01


def pair_speed(gamma, separation):
    r"""The speed :math:`\Gamma/(2\pi b)` of a pair of point vortices :math:`\pm\Gamma` a distance
    :math:`b` apart (Helmholtz 1858; Lamb 1932, Hydrodynamics, ch. VII); with :math:`+\Gamma` above, it
    moves in :math:`+x`."""
    return gamma / (2 * math.pi * separation)


def pair_setup(n, half_width, pair=PAIR, kernel="m4p", scheme="rk2", cfl=0.5) -> Setup:
    r"""The vortex pair of :data:`PAIR` on an unbounded ``n``-squared box :math:`[-L, L]^2`: Lamb-Oseen vortices
    (:func:`omega_exact` at :math:`t = 0`) of circulation :math:`+\Gamma` at :math:`(0, b/2)` and
    :math:`-\Gamma` at :math:`(0, -b/2)`; step at most :math:`0.9\times` the Lagrangian-CFL ``cfl`` step,
    shortened to end on ``t_end``.
    """
    grid = Grid((n, n), -half_width, half_width, "unbounded")
    config = solver.Config(grid, kernel=kernel, scheme=scheme)
    X, Y = grid.mesh()
    g, b, nu, t0 = pair["gamma"], pair["separation"], pair["nu"], pair["t0"]
    omega = omega_exact(X, Y - b / 2, 0.0, g, nu, t0) - omega_exact(X, Y + b / 2, 0.0, g, nu, t0)
    omega = jnp.asarray(omega, jnp.result_type(float))
    n_steps, save_every, dt = steps_for(pair["t_end"], 0.9 * solver.stable_dt(config, omega, nu, cfl=cfl))
    return Setup(config, solver.init_state(config, omega), solver.make_params(nu, dt), n_steps, save_every)


def centroid_x(grid, omega):
    r"""The :math:`x` of the centroid of :math:`|\omega|`, :math:`\int x|\omega|/\int|\omega|` (2-D)."""
    X, _ = grid.mesh()
    a = np.abs(np.asarray(omega))
    return float(np.sum(a * X) / np.sum(a))


def pair_check(n: int, half_width: float = 1.5, **kw):
    r"""Run the vortex pair of :func:`pair_setup` (``n`` squared, box :math:`[-L, L]^2`, ``kw`` passed on) to
    :math:`T`; return ``(check, row, (t, x, U))``: the :class:`Check` of the displacement of the centroid of
    :math:`|\omega|` (:func:`centroid_x`) over the point-vortex displacement :math:`UT` (:func:`pair_speed`),
    within :data:`TOL_PAIR`; the table row; the saved times, centroids and :math:`U`.
    """
    sp = pair_setup(n, half_width, **kw)
    _, traj = solver.simulate(sp.config, sp.state, sp.params, sp.n_steps, sp.save_every)
    t = np.concatenate([[float(sp.state.t)], np.asarray(traj.t)])
    x = np.array([centroid_x(sp.config.grid, w) for w in [sp.state.omega, *np.asarray(traj.omega)]])
    u_pair = pair_speed(PAIR["gamma"], PAIR["separation"])
    moved, expected = x[-1] - x[0], u_pair * (t[-1] - t[0])
    ratio = float(moved / expected)
    a = 2 * math.sqrt(PAIR["nu"] * PAIR["t0"])
    check = Check(f"vortex pair (b = {PAIR['separation']:g}, a/b = {a / PAIR['separation']:.3g}): centroid "
                  f"displacement at t={t[-1]:g} / (Gamma T / (2 pi b))", ratio, 1.0, f"within {TOL_PAIR:.0%}",
                  abs(ratio - 1) <= TOL_PAIR)
    row = {"pair_dt": float(sp.params.dt), "pair_displacement": float(moved),
           "pair_displacement_point_vortex": float(expected)}
    return check, row, (t, x, u_pair)


def omega_exact(X, Y, t, gamma, nu, t0):
    r"""The Lamb-Oseen vorticity :math:`\omega = \frac{\Gamma}{4\pi\nu(t + t_0)}e^{-r^2/(4\nu(t + t_0))}`,
    :math:`r^2 = X^2 + Y^2` (Oseen 1912; Lamb 1932, Hydrodynamics, §334a).
    """
    s = 4 * nu * (t + t0)
    return gamma / (math.pi * s) * np.exp(-(X**2 + Y**2) / s)


def velocity_exact(X, Y, t, gamma, nu, t0):
    r"""The Lamb-Oseen velocity :math:`u = u_\theta(r)(-Y, X)/r` with
    :math:`u_\theta = \frac{\Gamma}{2\pi r}(1 - e^{-r^2/(4\nu(t + t_0))})` (0 at :math:`r = 0`),
    stacked as ``(2, *X.shape)``.
    """
    r2 = X**2 + Y**2
    s = 4 * nu * (t + t0)
    ut = np.where(r2 == 0, 0.0, gamma / (2 * math.pi * np.where(r2 == 0, 1, r2)) * (1 - np.exp(-r2 / s)))
    return np.stack([-Y * ut, X * ut])


def setup(p) -> Setup:
    r"""The Lamb-Oseen vortex of :func:`omega_exact` at :math:`t = 0` on an unbounded ``n``-squared box
    :math:`[-L, L]^2` (``half_width`` = L); the step is at most
    :math:`0.9\times` :func:`jvortex.solver.stable_dt` at Lagrangian CFL ``cfl``,
    shortened to end on ``t_end``.
    """
    n, L = p["n"], p["half_width"]
    grid = Grid((n, n), -L, L, "unbounded")
    config = solver.Config(grid, kernel=p["kernel"], scheme=p["scheme"], remesh=p["remesh"], max_shift=p["max_shift"])
    X, Y = grid.mesh()
    omega = jnp.asarray(omega_exact(X, Y, 0.0, p["gamma"], p["nu"], p["t0"]), jnp.result_type(float))
    n_steps, save_every, dt = steps_for(p["t_end"], 0.9 * solver.stable_dt(config, omega, p["nu"], cfl=p["cfl"]))
    params = solver.make_params(p["nu"], dt)
    return Setup(config, solver.init_state(config, omega), params, n_steps, save_every)


def validate(quick: bool = False, outdir: str = "validation") -> Validation:
    r"""The free-space solver against the exact solution at 128 squared (``quick``: 64 squared).

    Checks: the velocity of the unbounded Biot-Savart solver at :math:`t = 0` against
    :func:`velocity_exact`, relative L2 error at most 1e-3 (8e-3 quick); the vorticity after the whole
    run against :func:`omega_exact`, at most 1e-2 (3e-2 quick); and the self-induced motion of the vortex
    pair of :func:`pair_setup`: the displacement of the centroid of :math:`|\omega|` after
    :math:`T = 2` within 1 % of :math:`\Gamma T/(2\pi b)` (:func:`pair_speed`), which fails when the step
    transports the particles with zero or reversed velocity. Draws ``<outdir>/lamb-oseen.png``.
    """
    p = CASE.params({"n": 64 if quick else 128})
    s = setup(p)
    grid = s.config.grid
    X, Y = grid.mesh()
    g, nu, t0 = p["gamma"], p["nu"], p["t0"]
    # 1. velocity from vorticity against the exact profile
    u = np.asarray(solver.operators(s.config).velocity(s.state.omega))
    ue = velocity_exact(X, Y, 0.0, g, nu, t0)
    err_u = float(np.linalg.norm(u - ue) / np.linalg.norm(ue))
    # 2. viscous decay over time
    state, traj = solver.simulate(s.config, s.state, s.params, s.n_steps, s.save_every)
    t_end = float(state.t)
    we = omega_exact(X, Y, t_end, g, nu, t0)
    err_w = float(np.linalg.norm(np.asarray(state.omega) - we) / np.linalg.norm(we))
    peak = np.asarray(traj.diagnostics["max_vorticity"])
    t = np.asarray(traj.t)
    tol_u = TOL_VELOCITY * (8 if quick else 1)
    tol_w = TOL_DECAY * (3 if quick else 1)
    checks = [
        Check("velocity from vorticity, rel. L2 error", err_u, 0.0, f"<= {tol_u:g}", err_u <= tol_u),
        Check(f"vorticity at t={t_end:g}, rel. L2 error", err_w, 0.0, f"<= {tol_w:g}", err_w <= tol_w),
    ]
    # 3. the vortex pair's self-induced motion
    check_p, row_p, (t_p, x_p, u_pair) = pair_check(grid.shape[0], p["half_width"], kernel=p["kernel"],
                                                    scheme=p["scheme"], cfl=p["cfl"])
    checks.append(check_p)
    rows = [{"n": grid.shape[0], "dt": float(s.params.dt), "steps": s.n_steps, "velocity_error": err_u,
             "vorticity_error": err_w, **row_p}]
    fig, axes = figure(1, 4, figsize=(18, 4))
    j0 = grid.shape[1] // 2
    x = grid.axes()[0]
    axes[0].plot(x, u[1][:, j0], "o", ms=3, label="jvortex")
    axes[0].plot(x, ue[1][:, j0], "k-", lw=1, label="exact")
    axes[0].set(xlabel="x (y = 0)", ylabel="u_y", title=f"velocity profile, t = 0 (err {err_u:.1e})")
    axes[0].legend()
    axes[1].plot(x, np.asarray(state.omega)[:, j0], "o", ms=3, label="jvortex")
    axes[1].plot(x, we[:, j0], "k-", lw=1, label="exact")
    axes[1].set(xlabel="x (y = 0)", ylabel="omega", title=f"vorticity at t = {t_end:g} (err {err_w:.1e})")
    axes[1].legend()
    tt = np.linspace(0, t_end, 100)
    axes[2].plot(t, peak, "o", label="jvortex")
    axes[2].plot(tt, g / (4 * math.pi * nu * (tt + t0)), "k-", lw=1, label="exact")
    axes[2].set(xlabel="t", ylabel="max omega", title="peak vorticity decay")
    axes[2].legend()
    axes[3].plot(t_p, x_p, "o", label="jvortex: centroid of |omega|")
    axes[3].plot(t_p, x_p[0] + u_pair * t_p, "k-", lw=1, label="point vortices, Gamma t/(2 pi b)")
    axes[3].set(xlabel="t", ylabel="x", title=f"vortex pair: self-induced motion ({check_p.value:.4f} of theory)")
    axes[3].legend()
    fig_path = save(fig, os.path.join(outdir, "lamb-oseen.png"))
    return Validation("lamb-oseen", CITATION, checks, fig_path, rows)


CASE = Case(
    name="lamb-oseen",
    description="2-D Lamb-Oseen vortex in free space (unbounded); exact velocity and viscous decay",
    defaults={"n": 128, "half_width": 1.5, "gamma": 1.0, "nu": 0.01, "t0": 1.0, "t_end": 1.0, "cfl": 0.5,
              "kernel": "m4p", "scheme": "rk2", "remesh": "stencil", "max_shift": 2},
    setup=setup,
    validate=validate,
)
