r"""Merger of two co-rotating Gaussian vortices in free space.

Two equal vortices of circulation :math:`\Gamma` and core radius :math:`a`
at distance :math:`b` co-rotate with period :math:`2\pi^2 b^2/\Gamma` and merge
when :math:`a/b` exceeds about 0.24 (Meunier, Le Dizès & Leweke 2005, C. R.
Physique 6). The default :math:`a/b = 0.3` merges within the first turn.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from jvortex import solver
from jvortex.app.cases.base import Case, Setup, steps_for
from jvortex.core.grid import Grid


def setup(p) -> Setup:
    r"""Two Gaussian vortices :math:`\omega = \frac{\Gamma}{\pi a^2}e^{-|x - x_\pm|^2/a^2}` at
    :math:`x_\pm = (\pm b/2, 0)` (``core`` = a, ``separation`` = b) on an unbounded ``n``-squared box
    :math:`[-L, L]^2`; the step is at most both :func:`jvortex.solver.stable_dt` at ``cfl`` and
    ``dt_max``, shortened to end on ``t_end`` in 20 saves.
    """
    n, L = p["n"], p["half_width"]
    grid = Grid((n, n), -L, L, "unbounded")
    config = solver.Config(grid, kernel=p["kernel"], scheme=p["scheme"], remesh=p["remesh"], max_shift=p["max_shift"])
    X, Y = grid.mesh()
    a, b, g = p["core"], p["separation"], p["gamma"]
    omega = sum(g / (math.pi * a**2) * np.exp(-((X - x0) ** 2 + Y**2) / a**2) for x0 in (-b / 2, b / 2))
    omega = jnp.asarray(omega, jnp.result_type(float))
    dt_max = min(solver.stable_dt(config, omega, p["nu"], cfl=p["cfl"]), p["dt_max"])
    n_steps, save_every, dt = steps_for(p["t_end"], dt_max, n_saves=20)
    params = solver.make_params(p["nu"], dt)
    return Setup(config, solver.init_state(config, omega), params, n_steps, save_every)


CASE = Case(
    name="vortex-merger",
    description="two co-rotating Gaussian vortices merging in free space (unbounded)",
    defaults={"n": 128, "half_width": 3.0, "gamma": 1.0, "core": 0.3, "separation": 1.0, "nu": 5e-4,
              "t_end": 20.0, "cfl": 0.5, "dt_max": 0.25, "kernel": "m4p", "scheme": "rk2", "remesh": "stencil",
              "max_shift": 2},
    setup=setup,
)
