r"""A Lamb-Oseen vortex carried once across a periodic box by a uniform stream.

Initial vorticity :math:`\omega_0 = \frac{\Gamma}{4\pi\nu t_0}e^{-r^2/(4\nu t_0)}`
centred at :math:`x_0`, free stream :math:`U_\infty = (1, 1/2)`, box
:math:`[0, 2\pi)^2`, run to :math:`T = 2\pi` (once across in x, half in y).
Reference: the vortex at :math:`x_0 + U_\infty t` with the Lamb-Oseen profile at
time :math:`t_0 + t`. The periodic images strain the vortex by
:math:`O(\Gamma/L^2)`, below the tolerances. Every kernel is run at Lagrangian
CFL numbers 0.1, 0.25, 0.5 and 1: the particle displacement per step is many
cells (the stencil remesher removes the common shift and is given enough
``max_shift`` for the rest).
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

CITATION = "Lamb-Oseen vortex (Oseen 1912; Lamb 1932) translated by a uniform stream (Galilean invariance)."

U_INF = (1.0, 0.5)
CFLS = (0.1, 0.25, 0.5, 1.0)
KERNELS = ("m4p", "lambda42", "lambda64")
# Tolerances at 128^2 (h = 0.049, core radius 0.4 = 8 h), RK4: centroid within
# h/20 of the exact position at every save; profile relative L2 error <= 1 % up
# to CFL 0.5 and <= 5 % at CFL 1, where the rotation inside the core (about
# 1 rad per step) dominates the time error. RK2 has a 16 % profile error at CFL
# 1 on this case (third-order local error of the core rotation), hence RK4 here.
# The quick run (64^2) has 2-4x the M4' kernel error: 5 % and 8 %.
TOL_POS = 0.05
TOL_PROFILE = {False: (0.01, 0.05), True: (0.05, 0.08)}  # quick -> (CFL <= 0.5, CFL 1)


def exact(grid, t, p):
    r"""``(omega, centre)``: the Lamb-Oseen vortex carried by :math:`U_\infty` on the periodic box, with
    centre :math:`c = (x_0 + U_\infty t) \bmod L` and
    :math:`\omega = \frac{\Gamma}{4\pi\nu(t_0 + t)}e^{-|x - c|^2/(4\nu(t_0 + t))}`, :math:`|x - c|` the
    distance to the nearest periodic image of the centre.
    """
    X, Y = grid.mesh()
    L = np.asarray(grid.length)
    c = (np.asarray(p["x0"]) + np.asarray(U_INF) * t) % L
    dx = (X - c[0] + L[0] / 2) % L[0] - L[0] / 2
    dy = (Y - c[1] + L[1] / 2) % L[1] - L[1] / 2
    s = 4 * p["nu"] * (p["t0"] + t)
    return p["gamma"] / (math.pi * s) * np.exp(-(dx**2 + dy**2) / s), c


def centroid(grid, omega):
    """Circular-mean centroid on the periodic box."""
    w = np.asarray(omega, float)
    out = []
    for a, (X, L) in enumerate(zip(grid.mesh(), grid.length)):
        th = 2 * np.pi * X / L
        out.append((np.angle(np.sum(w * np.exp(1j * th))) % (2 * np.pi)) * L / (2 * np.pi))
    return np.asarray(out)


def setup(p) -> Setup:
    r"""The vortex of :func:`exact` at :math:`t = 0` in the stream :math:`U_\infty = (1, 1/2)`.

    The step is at most the Lagrangian-CFL limit at ``cfl``
    (:func:`jvortex.solver.dt_limits`), shortened to end on ``t_end``; the stencil reach is
    :math:`M = \max(2, \lceil 1.1\max|u - \bar u|\,\Delta t/h + \tfrac12\rceil)`, enough for the
    vortex's own velocity over one step (the common shift :math:`U_\infty\Delta t` costs nothing).
    """
    n = p["n"]
    grid = Grid((n, n), 0.0, 2 * math.pi, "periodic")
    probe = solver.Config(grid, kernel=p["kernel"], remesh="stencil", max_shift=2)
    omega0, _ = exact(grid, 0.0, p)
    omega0 = jnp.asarray(omega0, jnp.result_type(float))
    lim = solver.dt_limits(probe, omega0, p["nu"], U_INF, cfl=p["cfl"])
    n_steps, save_every, dt = steps_for(p["t_end"], lim["lagrangian"])
    # enough stencil reach for the vortex's own velocity over one step
    u = solver.operators(probe).velocity(omega0)
    dev = float(jnp.max(jnp.abs(u - jnp.mean(u, axis=(1, 2), keepdims=True))))
    max_shift = max(2, math.ceil(1.1 * dev * dt / grid.h + 0.5))
    config = solver.Config(grid, kernel=p["kernel"], scheme=p["scheme"], remesh="stencil", max_shift=max_shift)
    params = solver.make_params(p["nu"], dt, U_INF)
    return Setup(config, solver.init_state(config, omega0), params, n_steps, save_every)


def validate(quick: bool = False, outdir: str = "validation") -> Validation:
    """Every kernel (M4', Λ4,2, Λ6,4) at Lagrangian CFL 0.1, 0.25, 0.5 and 1, 128 squared (``quick``:
    64 squared), RK4: the centroid (:func:`centroid`) within 0.05 h of the exact position at every
    save, and the relative L2 profile error after one crossing at most 1 % up to CFL 0.5 and 5 % at
    CFL 1 (quick: 5 % and 8 %), without stencil overflow. Draws ``<outdir>/transport.png``.
    """
    n = 64 if quick else 128
    checks, rows = [], []
    fig, axes = figure(1, 2, figsize=(12, 4.5))
    for k in KERNELS:
        perr_curve = []
        for cfl in CFLS:
            p = CASE.params({"n": n, "kernel": k, "cfl": cfl})
            s = setup(p)
            state, traj = solver.simulate(s.config, s.state, s.params, s.n_steps, s.save_every)
            grid = s.config.grid
            pos_err = 0.0
            for i, t in enumerate(np.asarray(traj.t)):
                _, c = exact(grid, float(t), p)
                d = (centroid(grid, traj.omega[i]) - c + np.pi) % (2 * np.pi) - np.pi
                pos_err = max(pos_err, float(np.max(np.abs(d))) / grid.h)
            we, _ = exact(grid, float(state.t), p)
            prof = float(np.linalg.norm(np.asarray(state.omega) - we) / np.linalg.norm(we))
            tol = TOL_PROFILE[quick][0 if cfl <= 0.5 else 1]
            ok = (pos_err <= TOL_POS) and (prof <= tol) and not bool(state.overflow)
            rows.append({"kernel": k, "cfl": cfl, "steps": s.n_steps, "dt": float(s.params.dt),
                         "max_shift": s.config.max_shift, "position_error_cells": pos_err, "profile_error": prof})
            checks.append(Check(f"{k} CFL {cfl}: max centroid error (cells), profile rel. L2 error",
                                [pos_err, prof], "exact", f"<= {TOL_POS:g} cells, <= {tol:g}", ok))
            perr_curve.append(prof)
        axes[0].semilogy(CFLS, perr_curve, "o-", label=k)
        if k == "lambda42":
            c = int(round(float(centroid(grid, state.omega)[1]) / grid.h)) % grid.shape[1]
            axes[1].plot(grid.axes()[0], np.asarray(state.omega)[:, c], "o", ms=3, label=f"jvortex {k}, CFL 1")
            axes[1].plot(grid.axes()[0], we[:, c], "k-", lw=1, label="exact")
    for tol in TOL_PROFILE[quick]:
        axes[0].axhline(tol, color="r", ls="--", lw=0.8)
    axes[0].set(xlabel="Lagrangian CFL", ylabel="profile rel. L2 error at T", title=f"vortex carried once across ({n}^2)")
    axes[0].legend()
    axes[1].set(xlabel="x (through the vortex centre)", ylabel="omega", title="profile after one crossing")
    axes[1].legend()
    fig_path = save(fig, os.path.join(outdir, "transport.png"))
    return Validation("transport", CITATION, checks, fig_path, rows)


CASE = Case(
    name="transport",
    description="Lamb-Oseen vortex carried once across a periodic box by a uniform stream",
    defaults={"n": 128, "gamma": 1.0, "nu": 1e-4, "t0": 400.0, "x0": (2.0, 3.0), "t_end": 2 * math.pi,
              "cfl": 0.5, "kernel": "m4p", "scheme": "rk4"},
    setup=setup,
    validate=validate,
)
