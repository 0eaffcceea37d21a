r"""Taylor-Green vortex (2-D, periodic): an exact viscous solution.

:math:`\omega = 2\sin x\sin y\,e^{-2\nu t}` on :math:`[0, 2\pi)^2`
(Taylor & Green 1937). The flow is a steady Euler solution decaying by
viscosity, so every error is the method's: remeshing, interpolation, time
stepping.

Being steady, it cannot tell whether the particles move at all: a step that
transports them with zero or reversed velocity reproduces it as well. The
validation therefore also runs it carried by a uniform stream
:math:`U_\infty`, whose exact solution is the translated decaying vortex
:math:`2\sin(x - U_\infty t)\sin(y - V_\infty t)\,e^{-2\nu t}` (Galilean
invariance); the vortex moves by :math:`(1, 1/2)` over the run, so a step
without transport is off by about 100 % and a reversed one by more.
The translation does not exercise the induced velocity (the Taylor-Green
field induces no transport of its own vorticity); the self-induced motion
of a vortex pair is checked in :mod:`jvortex.app.cases.lamb_oseen`.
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

CITATION = "G. I. Taylor & A. E. Green (1937), Proc. R. Soc. Lond. A 158, 499-521 (exact solution)."

# Tolerance: relative L2 error at t = 1. M4' is second order: at 64^2 with
# dt = 0.1 (Lagrangian CFL 0.1) the remeshing error is a few 1e-3; 1e-2 leaves
# room for float32 round-off but fails for a first-order or broken step.
TOL = {64: 1e-2, 32: 4e-2}
# The translated run (nu = 0.01, U_inf below) is held to the same tolerances: it measured 4.2e-3 at 64^2 and
# 1.1e-2 at 32^2 (float32), against 4.3e-3 and 1.4e-2 for the vortex at rest; without transport the error
# is 1.03, with the transport reversed 1.7.
U_INF = (1.0, 0.5)


def exact(grid, t, nu, u_inf=(0.0, 0.0)):
    r"""The Taylor-Green vorticity :math:`\omega = 2\sin x\sin y\,e^{-2\nu t}` on the nodes of ``grid``
    (Taylor & Green 1937), carried by the uniform stream ``u_inf`` :math:`= (U, V)`:
    :math:`2\sin(x - Ut)\sin(y - Vt)\,e^{-2\nu t}`.
    """
    X, Y = grid.mesh()
    return 2 * np.sin(X - u_inf[0] * t) * np.sin(Y - u_inf[1] * t) * np.exp(-2 * nu * t)


def setup(p) -> Setup:
    r"""The Taylor-Green vortex of :func:`exact` at :math:`t = 0` on the periodic ``n``-squared box
    :math:`[0, 2\pi)^2`, in the uniform stream ``u_inf``; the step is at most ``dt``, shortened to end on
    ``t_end``.
    """
    n = p["n"]
    grid = Grid((n, n), 0.0, 2 * math.pi, "periodic")
    config = solver.Config(grid, kernel=p["kernel"], scheme=p["scheme"], remesh=p["remesh"], max_shift=p["max_shift"])
    omega = jnp.asarray(exact(grid, 0.0, p["nu"]), jnp.result_type(float))
    n_steps, save_every, dt = steps_for(p["t_end"], p["dt"])
    params = solver.make_params(p["nu"], dt, u_inf=tuple(p["u_inf"]))
    return Setup(config, solver.init_state(config, omega), params, n_steps, save_every)


def decay_check(n: int, nu: float, u_inf=(0.0, 0.0)):
    r"""Run the vortex of :func:`setup` at ``n`` squared (:math:`\Delta t = 0.1`, to t = 1) for viscosity ``nu``
    in the stream ``u_inf``; return ``(check, row, (t, errors, max_vorticity))``: the :class:`Check` of the
    relative L2 vorticity error at t = 1 against :func:`exact` (tolerance :data:`TOL` for ``n``), the table
    row, and the error and peak vorticity at every save.
    """
    p = CASE.params({"n": n, "nu": nu, "u_inf": tuple(u_inf)})
    s = setup(p)
    state, traj = solver.simulate(s.config, s.state, s.params, s.n_steps, s.save_every)
    t = np.asarray(traj.t)
    errs = []
    for k in range(len(t)):
        ex = exact(s.config.grid, t[k], nu, u_inf)
        errs.append(float(np.linalg.norm(np.asarray(traj.omega[k]) - ex) / np.linalg.norm(ex)))
    err = errs[-1]
    moving = any(u_inf)
    label = f"nu={nu}" + (f", carried by U_inf={tuple(u_inf)} (exact: the translated vortex)" if moving else "")
    row = {"nu": nu, "u_inf": list(u_inf), "n": n, "dt": float(s.params.dt), "t": float(t[-1]), "rel_l2_error": err}
    check = Check(f"rel. L2 vorticity error at t=1, {label}", err, 0.0, f"<= {TOL[n]:g}", err <= TOL[n])
    return check, row, (t, errs, np.asarray(traj.diagnostics["max_vorticity"]))


def validate(quick: bool = False, outdir: str = "validation") -> Validation:
    r"""The Taylor-Green decay at 64 squared (``quick``: 32 squared), :math:`\Delta t = 0.1`, to t = 1,
    for :math:`\nu = 0.01` and 0.05 at rest and for :math:`\nu = 0.01` carried by the stream
    :data:`U_INF` = (1, 1/2) (:func:`decay_check`): the relative L2 vorticity error against :func:`exact`
    must be at most 1e-2 (4e-2 at 32 squared). The translated run fails when the step transports the
    particles with zero or reversed velocity. Draws ``<outdir>/taylor-green.png``.
    """
    n = 32 if quick else 64
    checks, rows = [], []
    fig, axes = figure(1, 2, figsize=(10, 4))
    for nu, u_inf in ((0.01, (0.0, 0.0)), (0.05, (0.0, 0.0)), (0.01, U_INF)):
        check, row, (t, errs, amp) = decay_check(n, nu, u_inf)
        checks.append(check)
        rows.append(row)
        if not any(u_inf):
            axes[0].semilogy(t, amp, "o", label=f"jvortex, nu={nu}")
            tt = np.linspace(0, t[-1], 100)
            axes[0].semilogy(tt, 2 * np.exp(-2 * nu * tt), "k-", lw=0.8)
        axes[1].semilogy(t, errs, "o-", label=f"nu={nu}" + (f", U_inf={u_inf}" if any(u_inf) else ""))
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
              "max_shift": 2, "u_inf": (0.0, 0.0)},
    setup=setup,
    validate=validate,
)
