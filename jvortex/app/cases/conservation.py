r"""Invariants in free space (float64, unbounded box, vorticity well inside it).

* Total circulation :math:`\Gamma = \int\omega\,dx` of a Lamb-Oseen vortex over
  1,000 steps: remeshing conserves it exactly and the finite-difference
  diffusion only loses the (negligible) flux through the box edge.
* Linear impulse :math:`I = (\int y\omega, -\int x\omega)` of a translating
  counter-rotating vortex pair (effectively inviscid, :math:`\nu = 10^{-8}`)
  over 1,000 steps. The discrete velocity at the particles is the
  interpolation of a grid velocity computed by an antisymmetric discrete
  convolution from the remeshed particles themselves, so
  :math:`\sum_p q_p u_p = \omega^\top K \omega = 0` at every stage, and
  remeshing with M4' preserves first moments: the impulse is conserved to
  round-off.
"""

from __future__ import annotations

import math
import os

import jax
import jax.numpy as jnp
import numpy as np

from jvortex import solver
from jvortex.app.cases.base import Case, Check, Setup, Validation, x64
from jvortex.app.plotting import figure, save
from jvortex.core.grid import Grid

CITATION = ("Conservation of circulation and linear impulse for the Euler/Navier-Stokes equations in free space "
            "(Saffman 1992, Vortex Dynamics, ch. 3); tolerances from the issue: 1e-10 and 1e-6 relative.")

TOL_CIRCULATION = 1e-10
TOL_IMPULSE = 1e-6
N_STEPS = 1000


def _gauss(X, Y, x0, y0, gamma, sigma):
    return gamma / (math.pi * sigma**2) * np.exp(-((X - x0) ** 2 + (Y - y0) ** 2) / sigma**2)


def setup(p) -> Setup:
    r"""The flow of parameter dict ``p`` on an unbounded ``n``-squared box :math:`[-L, L]^2`
    (``half_width`` = L), ``steps`` steps in about 20 saves.

    With ``flow == "pair"`` two Gaussian vortices of circulation :math:`\pm\Gamma` (``gamma``) at
    :math:`(0, \pm d/2)` (``separation`` = d), otherwise one at the origin; each is
    :math:`\omega = \Gamma/(\pi\sigma^2)\,e^{-|x - x_0|^2/\sigma^2}` with core ``sigma``. float64 when
    ``jax_enable_x64`` is on, else float32.
    """
    n = p["n"]
    grid = Grid((n, n), -p["half_width"], p["half_width"], "unbounded")
    config = solver.Config(grid, kernel=p["kernel"])
    X, Y = grid.mesh()
    if p["flow"] == "pair":
        d = p["separation"]
        omega = _gauss(X, Y, 0.0, d / 2, p["gamma"], p["sigma"]) - _gauss(X, Y, 0.0, -d / 2, p["gamma"], p["sigma"])
    else:
        omega = _gauss(X, Y, 0.0, 0.0, p["gamma"], p["sigma"])
    dtype = jnp.float64 if jax.config.jax_enable_x64 else jnp.float32
    omega = jnp.asarray(omega, dtype)
    params = solver.make_params(p["nu"], p["dt"], dtype=dtype)
    return Setup(config, solver.init_state(config, omega), params, p["steps"], max(1, p["steps"] // 20))


def validate(quick: bool = False, outdir: str = "validation") -> Validation:
    r"""Conservation of circulation and linear impulse over 1,000 steps (200 with ``quick``), float64.

    The relative drift :math:`\max_t|\Gamma(t) - \Gamma(0)|/|\Gamma(0)|` of
    :math:`\Gamma = \int\omega\,dx` for one viscous vortex (:math:`\nu = 10^{-3}`,
    :math:`\Delta t = 0.01`) must be at most 1e-10, and that of the impulse
    :math:`I = (\int y\omega\,dx, -\int x\omega\,dx)` for the counter-rotating pair
    (:math:`\nu = 10^{-8}`, :math:`\Delta t = 10^{-3}`) at most 1e-6 (Saffman 1992, Vortex
    Dynamics, ch. 3: both are invariants in free space). Draws ``<outdir>/conservation.png``.
    """
    with x64(True):
        return _validate(quick, outdir)


def _validate(quick, outdir):
    steps = 200 if quick else N_STEPS
    checks, rows = [], []
    fig, axes = figure(1, 2, figsize=(11, 4))
    # circulation of a viscous vortex
    p = CASE.params({"flow": "vortex", "steps": steps, "nu": 1e-3, "dt": 0.01})
    s = setup(p)
    _, traj = solver.simulate(s.config, s.state, s.params, s.n_steps, s.save_every, save_fields=False)
    g0 = float(np.sum(np.asarray(s.state.omega)) * s.config.grid.cell_volume)
    circ = np.asarray(traj.diagnostics["circulation"])
    drift = float(np.max(np.abs(circ - g0)) / abs(g0))
    checks.append(Check(f"circulation drift over {steps} steps (relative)", drift, 0.0,
                        f"<= {TOL_CIRCULATION:g}", drift <= TOL_CIRCULATION))
    rows.append({"quantity": "circulation", "steps": steps, "relative_drift": drift})
    axes[0].semilogy(np.asarray(traj.t), np.maximum(np.abs(circ - g0) / abs(g0), 1e-17), "o-")
    axes[0].axhline(TOL_CIRCULATION, color="r", ls="--")
    axes[0].set(xlabel="t", ylabel="|Γ(t) - Γ(0)| / |Γ(0)|", title="circulation, Lamb-Oseen (float64)")
    # impulse of an inviscid pair
    p = CASE.params({"flow": "pair", "steps": steps, "nu": 1e-8, "dt": 0.001})
    s = setup(p)
    state, traj = solver.simulate(s.config, s.state, s.params, s.n_steps, s.save_every, save_fields=False)
    X, Y = s.config.grid.mesh()
    w0 = np.asarray(s.state.omega)
    v = s.config.grid.cell_volume
    i0 = np.array([np.sum(Y * w0), -np.sum(X * w0)]) * v
    imp = np.asarray(traj.diagnostics["impulse"])
    drift = float(np.max(np.linalg.norm(imp - i0, axis=1)) / np.linalg.norm(i0))
    moved = float(np.sum(X * np.abs(np.asarray(state.omega))) / np.sum(np.abs(np.asarray(state.omega))))
    checks.append(Check(f"linear impulse drift over {steps} steps (relative)", drift, 0.0,
                        f"<= {TOL_IMPULSE:g}", drift <= TOL_IMPULSE))
    rows.append({"quantity": "impulse", "steps": steps, "relative_drift": drift, "pair_travel": moved})
    axes[1].semilogy(np.asarray(traj.t), np.maximum(np.linalg.norm(imp - i0, axis=1) / np.linalg.norm(i0), 1e-17),
                     "o-")
    axes[1].axhline(TOL_IMPULSE, color="r", ls="--")
    axes[1].set(xlabel="t", ylabel="|I(t) - I(0)| / |I(0)|", title=f"impulse, vortex pair (travelled {moved:.2f})")
    fig_path = save(fig, os.path.join(outdir, "conservation.png"))
    return Validation("conservation", CITATION, checks, fig_path, rows)


CASE = Case(
    name="conservation",
    description="circulation and linear impulse in free space over 1,000 steps (float64)",
    defaults={"flow": "pair", "n": 64, "half_width": 1.5, "gamma": 1.0, "sigma": 0.15, "separation": 0.6,
              "nu": 1e-8, "dt": 0.001, "steps": N_STEPS, "kernel": "m4p"},
    setup=setup,
    validate=validate,
)
