r"""Taylor-Green vortex (2-D, periodic): an exact viscous solution.

:math:`\omega = 2\sin x\sin y\,e^{-2\nu t}` on :math:`[0, 2\pi)^2`
(Taylor & Green 1937). The flow is a steady Euler solution decaying by
viscosity, so every error is the method's: remeshing, interpolation, time
stepping.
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

CITATION = "G. I. Taylor & A. E. Green (1937), Proc. R. Soc. Lond. A 158, 499-521 (exact solution)."

# Tolerance: relative L2 error at t = 1. M4' is second order: at 64^2 with
# dt = 0.1 (Lagrangian CFL 0.1) the remeshing error is a few 1e-3; 1e-2 leaves
# room for float32 round-off but fails for a first-order or broken step.
TOL = {64: 1e-2, 32: 4e-2}


def exact(grid, t, nu):
    r"""The Taylor-Green vorticity :math:`\omega = 2\sin x\sin y\,e^{-2\nu t}` on the nodes of ``grid``
    (Taylor & Green 1937).
    """
    X, Y = grid.mesh()
    return 2 * np.sin(X) * np.sin(Y) * np.exp(-2 * nu * t)


def setup(p) -> Setup:
    r"""The Taylor-Green vortex of :func:`exact` at :math:`t = 0` on the periodic ``n``-squared box
    :math:`[0, 2\pi)^2`; the step is at most ``dt``, shortened to end on ``t_end``.
    """
    n = p["n"]
    grid = Grid((n, n), 0.0, 2 * math.pi, "periodic")
    config = solver.Config(grid, kernel=p["kernel"], scheme=p["scheme"], remesh=p["remesh"], max_shift=p["max_shift"])
    omega = jnp.asarray(exact(grid, 0.0, p["nu"]), jnp.result_type(float))
    n_steps, save_every, dt = steps_for(p["t_end"], p["dt"])
    params = solver.make_params(p["nu"], dt)
    return Setup(config, solver.init_state(config, omega), params, n_steps, save_every)


def validate(quick: bool = False, outdir: str = "validation") -> Validation:
    r"""The Taylor-Green decay at 64 squared (``quick``: 32 squared), :math:`\Delta t = 0.1`, to t = 1,
    for :math:`\nu = 0.01` and 0.05: the relative L2 vorticity error against :func:`exact` must be at
    most 1e-2 (4e-2 at 32 squared). Draws ``<outdir>/taylor-green.png``.
    """
    n = 32 if quick else 64
    checks, rows = [], []
    fig, axes = figure(1, 2, figsize=(10, 4))
    for nu in (0.01, 0.05):
        p = CASE.params({"n": n, "nu": nu})
        s = setup(p)
        state, traj = solver.simulate(s.config, s.state, s.params, s.n_steps, s.save_every)
        t = np.asarray(traj.t)
        errs = []
        for k in range(len(t)):
            ex = exact(s.config.grid, t[k], nu)
            errs.append(float(np.linalg.norm(np.asarray(traj.omega[k]) - ex) / np.linalg.norm(ex)))
        err = errs[-1]
        rows.append({"nu": nu, "n": n, "dt": float(s.params.dt), "t": float(t[-1]), "rel_l2_error": err})
        checks.append(Check(f"rel. L2 vorticity error at t=1, nu={nu}", err, 0.0, f"<= {TOL[n]:g}", err <= TOL[n]))
        amp = np.asarray(traj.diagnostics["max_vorticity"])
        axes[0].semilogy(t, amp, "o", label=f"jvortex, nu={nu}")
        tt = np.linspace(0, t[-1], 100)
        axes[0].semilogy(tt, 2 * np.exp(-2 * nu * tt), "k-", lw=0.8)
        axes[1].semilogy(t, errs, "o-", label=f"nu={nu}")
    axes[0].set(xlabel="t", ylabel="max |omega|", title=f"Taylor-Green {n}^2: decay vs exact (lines)")
    axes[0].legend()
    axes[1].axhline(TOL[n], color="r", ls="--", label="tolerance")
    axes[1].set(xlabel="t", ylabel="relative L2 error", title="error against the exact solution")
    axes[1].legend()
    fig_path = save(fig, os.path.join(outdir, "taylor-green.png"))
    return Validation("taylor-green", CITATION, checks, fig_path, rows)


CASE = Case(
    name="taylor-green",
    description="2-D Taylor-Green vortex, periodic; exact viscous decay",
    defaults={"n": 64, "nu": 0.01, "dt": 0.1, "t_end": 1.0, "kernel": "m4p", "scheme": "rk2", "remesh": "stencil",
              "max_shift": 2},
    setup=setup,
    validate=validate,
)
