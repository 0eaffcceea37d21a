r"""The circular cylinder in a free stream: the setup the cylinder cases share.

Units: diameter :math:`D = 1`, free stream :math:`U = 1` along x, so
:math:`\nu = 1/Re` and the time :math:`T = tU/R = 2t`. The cylinder is held
fixed at the origin of an unbounded grid and the free stream switches on at
:math:`t = 0` (in its own frame, the impulsively started cylinder). The box is
``[x0, x1] x [y0, y1]`` diameters with ``resolution`` grid points per
diameter; an outflow band of ``damping`` cells damps the wake that leaves it.

The time step is :math:`\Delta t = c\,h/U` (``cfl`` = c), bounded by the
explicit-diffusion and stencil limits (:func:`jvortex.solver.dt_limits`).
Near the wall the vorticity is about :math:`U/\varepsilon`, so c = 0.5 gives
a Lagrangian CFL number of about 0.3.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from jvortex import solver
from jvortex.app.cases.base import Setup, steps_for
from jvortex.bodies.motions import Body, Fixed, Oscillating
from jvortex.bodies.shapes import Circle
from jvortex.core.diagnostics import force_coefficients, impulse, impulse_force
from jvortex.core.grid import Grid

DEFAULTS = {
    "re": 550.0,
    "resolution": 64,
    "x0": -1.5,
    "x1": 4.5,
    "y0": -1.5,
    "y1": 1.5,
    "t_end": 3.0,
    "cfl": 0.5,
    "damping": 0,
    "smoothing": 1.5,
    "mask_shift": 1.0,
    "iterations": 1,
    "lam": 1e8,
    "kernel": "m4p",
    "scheme": "rk2",
    "max_shift": 2,
    "n_saves": 10,
}


def make_grid(p) -> Grid:
    r"""The unbounded grid of the box ``[x0, x1] x [y0, y1]`` (in diameters) with spacing
    :math:`h = 1/\text{resolution}`; the upper corner is rounded to a whole number of cells,
    :math:`x_0 + \mathrm{round}((x_1 - x_0)/h)\,h`.
    """
    h = 1.0 / p["resolution"]
    nx = int(round((p["x1"] - p["x0"]) / h))
    ny = int(round((p["y1"] - p["y0"]) / h))
    return Grid((nx, ny), (p["x0"], p["y0"]), (p["x0"] + nx * h, p["y0"] + ny * h), "unbounded")


def motion(p):
    """The body's motion: fixed unless the case sets an oscillation amplitude."""
    amp = p.get("amplitude", 0.0)
    if amp:
        direction = np.array([1.0, 0.0]) if p.get("direction", "inline") == "inline" else np.array([0.0, 1.0])
        return Oscillating(jnp.zeros(2), jnp.asarray(amp * direction), jnp.asarray(p["frequency"]))
    return Fixed(jnp.zeros(2))


def setup(p, u_inf=(1.0, 0.0)) -> Setup:
    r"""The cylinder of diameter 1 at the origin in the free stream ``u_inf`` (:math:`\nu = 1/Re`).

    The body moves as :func:`motion` says (fixed unless ``amplitude`` is set). The reference speed is
    :math:`U = \max(|U_\infty|, 2\pi A f)`; the step is at most
    :math:`\Delta t \le \min(c\,h/U,\ 0.9\,h^2/(2\nu),\ 0.9(M - \tfrac12)h/U)` (``cfl`` = c,
    ``max_shift`` = M: the advective, explicit-diffusion and stencil limits), shortened to end on ``t_end``
    (:func:`~jvortex.app.cases.base.steps_for`).
    A nonzero ``kick`` adds the Gaussian vortex
    :math:`\Gamma_k/(\pi a^2)\,e^{-|x - (1.25, 0.5)|^2/a^2}`, :math:`a = 0.25`, which breaks the
    symmetry. Unless ``start_sheet`` is false the initial state is the impulsive start's vortex sheet
    (:func:`jvortex.solver.enforce_bodies`). ``extras``: ``nu``, ``u_ref``, ``length`` (1) and ``vmax``.
    """
    grid = make_grid(p)
    config = solver.Config(grid, kernel=p["kernel"], scheme=p["scheme"], max_shift=p["max_shift"],
                           smoothing=p["smoothing"], mask_shift=p["mask_shift"],
                           penalization_iterations=p["iterations"], damping_width=p["damping"])
    nu = 1.0 / p["re"]
    body = Body(Circle(jnp.asarray(0.5)), motion(p))
    u_ref = max(float(np.hypot(*u_inf)), 2 * math.pi * p.get("amplitude", 0.0) * p.get("frequency", 0.0))
    dt_max = p["cfl"] * grid.h / u_ref
    dt_max = min(dt_max, 0.9 * grid.h**2 / (2 * nu), 0.9 * (p["max_shift"] - 0.5) * grid.h / u_ref)
    n_steps, save_every, dt = steps_for(p["t_end"], dt_max, n_saves=p["n_saves"])
    params = solver.make_params(nu, dt, jnp.asarray(u_inf), bodies=(body,), lam=p["lam"])
    omega = np.zeros(grid.shape)
    if p.get("kick", 0.0):  # a small vortex behind the body breaks the symmetry so shedding starts early
        X, Y = grid.mesh()
        core = 0.25
        omega += p["kick"] / (np.pi * core**2) * np.exp(-((X - 1.25) ** 2 + (Y - 0.5) ** 2) / core**2)
    omega = jnp.asarray(omega, jnp.result_type(float))
    state = solver.init_state(config, omega, bodies=params.bodies)
    if p.get("start_sheet", True):
        state = solver.enforce_bodies(config, state, params)
    return Setup(config, state, params, n_steps, save_every, {"nu": nu, "u_ref": u_ref, "length": 1.0,
                                                          "vmax": 20.0 if p["re"] >= 300 else 5.0})


def drag_history(series, dt, impulse0, u_ref=1.0, diameter=1.0):
    r"""``(T, C_pen, C_imp)``: the drag coefficient of each step by momentum exchange and by the
    vortical impulse, against :math:`T = tU/R` at the step's start :math:`t^n`.

    ``impulse0`` is the impulse of the initial state (the impulsive start's sheet
    has one). ``C_imp[n] = -(I^{n+1} - I^n)/\Delta t`` comes from the same step as
    ``C_pen[n]``, so the two are compared index by index.
    """
    t = np.asarray(series["t"])
    c_pen = force_coefficients(np.asarray(series["force"])[:, 0, 0], u_ref, diameter)
    _, f_imp = impulse_force(np.concatenate([[t[0] - dt], t]),
                             np.concatenate([np.asarray(impulse0)[None], np.asarray(series["impulse"])]))
    c_imp = force_coefficients(f_imp[:, 0], u_ref, diameter)
    R = diameter / 2
    return (t - dt) * u_ref / R, c_pen, c_imp


def initial_impulse(setup):
    """The impulse of ``setup.state`` (for :func:`drag_history`)."""
    return np.asarray(impulse(setup.config.grid, setup.state.omega))
