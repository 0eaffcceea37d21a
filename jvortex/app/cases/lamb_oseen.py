r"""Lamb-Oseen vortex (2-D, unbounded): an exact viscous solution in free space.

.. math::
   \omega = \frac{\Gamma}{4\pi\nu(t + t_0)} e^{-r^2/(4\nu(t+t_0))}, \qquad
   u_\theta = \frac{\Gamma}{2\pi r}\Big(1 - e^{-r^2/(4\nu(t+t_0))}\Big)

(Oseen 1912; Lamb 1932). Checks the unbounded Biot-Savart solver against the
exact velocity profile, and the whole step (transport, remeshing,
finite-difference diffusion on unbounded axes) against the exact decay.
"""

from __future__ import annotations

import math
import os

import jax.numpy as jnp
import numpy as np

from jvortex import solver
from jvortex.core.grid import Grid
from jvortex.app.plotting import figure, save
from jvortex.app.cases.base import Case, Check, Setup, Validation, steps_for

CITATION = "C. W. Oseen (1912), Ark. Mat. Astron. Fys. 7; H. Lamb (1932), Hydrodynamics, 6th ed., §334a (exact solution)."

# Tolerances (relative L2): the order-6 regularised Green's function at 128^2
# (eps = 2h, core radius 0.2 = 8.5 h) gives the velocity to ~1e-4; the step's
# error after t = 1 is dominated by the second-order finite-difference
# diffusion and M4' remeshing, ~1e-3.
TOL_VELOCITY = 1e-3
TOL_DECAY = 1e-2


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
    """The free-space solver against the exact solution at 128 squared (``quick``: 64 squared).

    Checks: the velocity of the unbounded Biot-Savart solver at :math:`t = 0` against
    :func:`velocity_exact`, relative L2 error at most 1e-3 (8e-3 quick); the vorticity after the whole
    run against :func:`omega_exact`, at most 1e-2 (3e-2 quick). Draws ``<outdir>/lamb-oseen.png``.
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
    rows = [{"n": grid.shape[0], "dt": float(s.params.dt), "steps": s.n_steps, "velocity_error": err_u,
             "vorticity_error": err_w}]
    fig, axes = figure(1, 3, figsize=(14, 4))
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
