r"""The remeshed vortex particle step and its ``lax.scan`` drivers.

One step of :math:`\Delta t` (2-D and 3-D alike):

1. half a step of viscous diffusion on the grid, :math:`\omega \leftarrow e^{\nu\Delta t\Delta/2}\omega`;
2. particles are born on every node with the node's vorticity;
3. they are transported (and, in 3-D, stretched) by an explicit Runge-Kutta
   scheme whose every stage solves the velocity of the current particles on the
   grid, :math:`u = U_\infty + \nabla\times(-\Delta)^{-1}\omega`
   (:mod:`jvortex.transport`, :mod:`jvortex.poisson`);
4. they are remeshed onto the grid with a high-order kernel (:mod:`jvortex.remesh`);
5. the second half step of diffusion.

The static, hashable :class:`Config` fixes shapes and code paths; the
:class:`Params` pytree holds everything one may differentiate; :class:`State`
is the evolving pytree. ``make_step(config)`` returns the pure
``step(state, params) -> state`` that composes with ``jit``, ``vmap`` and
``grad``. The Lagrangian CFL number :math:`\Delta t\|\nabla u\|_\infty`, not
:math:`|u|\Delta t/h`, limits the step (:func:`stable_dt`).

Precision: float32 unless ``jax_enable_x64`` is on and the inputs are
float64. Round-off of one step is ~1e-7 relative in float32 and ~1e-15 in
float64; the invariant tests use float64.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .diagnostics import make_diagnostics
from .grid import Grid
from .kernels import get_kernel
from .operators import make_diffusion, make_gradient
from .poisson import UNBOUNDED_ORDERS, make_velocity_solver
from .remesh import METHODS, make_remesher, stencil_overflow
from .transport import get_scheme, rk_transport

__all__ = [
    "Config",
    "Params",
    "State",
    "Trajectory",
    "make_params",
    "init_state",
    "make_step",
    "make_simulate",
    "simulate",
    "stable_dt",
    "dt_limits",
]


@dataclasses.dataclass(frozen=True)
class Config:
    """Static configuration: everything that fixes shapes and code paths.

    Attributes:
      grid: the :class:`~jvortex.grid.Grid`.
      kernel: remeshing/interpolation kernel (``"m4p"``, ``"lambda42"``, ``"lambda64"``, ``"linear"``).
      scheme: time integrator (``"rk2"`` Heun, ``"rk4"``, ``"euler"``).
      remesh: ``"stencil"`` (scatter-free, default) or ``"scatter"``.
      max_shift: stencil form: the largest particle excursion in cells beyond
        the common shift; :func:`stable_dt` respects it and the step flags any
        overflow.
      poisson_order, poisson_sigma: regularisation of the unbounded Green's
        function: order (2-D: 2, 4, 6; 3-D: 2, 4; ``None``: the highest) and
        smoothing radius in grid spacings.
    """

    grid: Grid
    kernel: str = "m4p"
    scheme: str = "rk2"
    remesh: str = "stencil"
    max_shift: int = 2
    poisson_order: int | None = None
    poisson_sigma: float = 2.0

    def __post_init__(self):
        if not isinstance(self.grid, Grid):
            raise ValueError(f"grid={self.grid!r}: expected a jvortex.Grid")
        get_kernel(self.kernel)
        get_scheme(self.scheme)
        if self.remesh not in METHODS:
            raise ValueError(f"remesh={self.remesh!r}: allowed values are {METHODS}")
        if int(self.max_shift) != self.max_shift or self.max_shift < 1:
            raise ValueError(f"max_shift={self.max_shift!r}: must be an integer >= 1")
        # builds (and so checks) the remesher for grid size vs kernel support
        make_remesher(self.grid, self.kernel, self.remesh, self.max_shift)
        if not (self.grid.all_periodic or self.grid.all_unbounded):
            raise ValueError(f"grid.boundary={self.grid.boundary!r}: mixed periodic/unbounded axes are not "
                             "supported by the velocity solver yet; use all 'periodic' or all 'unbounded'")
        if self.grid.all_unbounded:
            allowed = UNBOUNDED_ORDERS[self.grid.ndim]
            if self.poisson_order is not None and self.poisson_order not in allowed:
                raise ValueError(f"poisson_order={self.poisson_order!r}: allowed values in {self.grid.ndim}-D are "
                                 f"{allowed} (or None for the highest)")
            if not (self.poisson_sigma > 0 and math.isfinite(self.poisson_sigma)):
                raise ValueError(f"poisson_sigma={self.poisson_sigma!r}: must be a positive number of grid spacings")

    @property
    def ndim(self) -> int:
        return self.grid.ndim

    @property
    def omega_shape(self) -> tuple[int, ...]:
        return self.grid.shape if self.grid.ndim == 2 else (3,) + self.grid.shape


def _pytree(cls):
    fields = [f.name for f in dataclasses.fields(cls)]
    return jax.tree_util.register_dataclass(cls, data_fields=fields, meta_fields=[])


@_pytree
@dataclasses.dataclass(frozen=True)
class Params:
    """Differentiable parameters (a pytree of arrays).

    Attributes:
      nu: kinematic viscosity (> 0).
      dt: time step (> 0).
      u_inf: free-stream velocity, shape ``(ndim,)``.
    """

    nu: Any
    dt: Any
    u_inf: Any


@_pytree
@dataclasses.dataclass(frozen=True)
class State:
    """The evolving state: grid vorticity, time, step count, stencil-overflow flag."""

    omega: Any
    t: Any
    step: Any
    overflow: Any


@_pytree
@dataclasses.dataclass(frozen=True)
class Trajectory:
    """What :func:`simulate` saves every ``save_every`` steps (leading axis: save index)."""

    t: Any
    omega: Any
    diagnostics: Any


def _is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def make_params(nu, dt, u_inf=None, *, ndim: int = 2, dtype=None) -> Params:
    """Build :class:`Params`, checking concrete values.

    Raises:
      ValueError: for non-positive or non-finite ``nu`` or ``dt``, or a
        ``u_inf`` of the wrong length.
    """
    dtype = dtype or jnp.result_type(float)
    for name, v in (("nu", nu), ("dt", dt)):
        if _is_concrete(v):
            arr = np.asarray(v)
            if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
                raise ValueError(f"{name}={v!r}: must be finite and > 0")
    if u_inf is None:
        u_inf = jnp.zeros(ndim, dtype)
    u_inf = jnp.asarray(u_inf, dtype)
    if u_inf.shape[-1:] != (ndim,):
        raise ValueError(f"u_inf={u_inf!r}: expected shape ({ndim},)")
    if _is_concrete(u_inf) and not bool(jnp.all(jnp.isfinite(u_inf))):
        raise ValueError(f"u_inf={u_inf!r}: must be finite")
    return Params(jnp.asarray(nu, dtype), jnp.asarray(dt, dtype), u_inf)


def init_state(config: Config, omega, t: float = 0.0) -> State:
    """Initial :class:`State` from a grid vorticity field.

    Raises:
      ValueError: if ``omega`` has the wrong shape, a non-float dtype, or
        non-finite values.
    """
    if not hasattr(omega, "shape") or not hasattr(omega, "dtype"):
        omega = np.asarray(omega)
    if tuple(omega.shape) != config.omega_shape:
        raise ValueError(f"omega.shape={tuple(omega.shape)!r}: expected {config.omega_shape!r} for this grid")
    if not jnp.issubdtype(omega.dtype, jnp.floating):
        raise ValueError(f"omega.dtype={omega.dtype}: expected a floating dtype (float32 or float64)")
    omega = jnp.asarray(omega)
    if _is_concrete(omega) and not bool(jnp.all(jnp.isfinite(omega))):
        raise ValueError("omega: contains non-finite values (NaN or inf)")
    return State(omega, jnp.asarray(t, omega.dtype), jnp.asarray(0, jnp.int32), jnp.asarray(False))


@functools.lru_cache(maxsize=64)
def _operators(config: Config):
    grid = config.grid
    velocity = make_velocity_solver(grid, config.poisson_order, config.poisson_sigma)
    remesher = make_remesher(grid, config.kernel, config.remesh, config.max_shift)
    return velocity, remesher, make_diffusion(grid), make_gradient(grid)


def make_step(config: Config):
    """Return the pure ``step(state, params) -> state`` for ``config``."""
    grid = config.grid
    velocity, rm, diffuse, grad = _operators(config)
    nd = grid.ndim
    stencil = config.remesh == "stencil"

    def field_rates(omega, u_inf):
        u = velocity(omega)
        stretch = None
        if nd == 3:
            g = grad(u)  # g[i, j] = d_j u_i (of the induced velocity: U_inf has none)
            stretch = jnp.einsum("j...,ij...->i...", omega, g)
        return u + u_inf.astype(omega.dtype).reshape((nd,) + (1,) * nd), stretch

    def step(state: State, params: Params) -> State:
        if jnp.shape(params.u_inf) != (nd,):
            raise ValueError(f"params.u_inf.shape={jnp.shape(params.u_inf)!r}: expected ({nd},) for this grid")
        dt = params.dt.astype(state.omega.dtype)
        half_nu_dt = params.nu.astype(state.omega.dtype) * dt / 2
        omega = diffuse(state.omega, half_nu_dt)
        first = field_rates(omega, params.u_inf)
        flags = []  # stencil overflow of every remeshed stage (collected while tracing)

        def rates(disp, q):
            if stencil:
                flags.append(stencil_overflow(grid, disp, config.max_shift))
            w = rm.remesh(q, disp)
            u, s = field_rates(w, params.u_inf)
            return rm.interpolate(u, disp), (None if s is None else rm.interpolate(s, disp))

        disp, q = rk_transport(rates, omega, dt, config.scheme, first)
        overflow = state.overflow
        if stencil:
            for flag in flags + [stencil_overflow(grid, disp, config.max_shift)]:
                overflow = overflow | flag
        omega = diffuse(rm.remesh(q, disp), half_nu_dt)
        # non-finite positions would be dropped silently by index-based remeshing: propagate them
        omega = jnp.where(jnp.isfinite(jnp.sum(disp)), omega, jnp.nan)
        return State(omega, state.t + dt, state.step + 1, overflow)

    return step


def make_simulate(config: Config, n_steps: int, save_every: int | None = None, *, save_fields: bool = True,
                  checkpoint: bool = False):
    """Return the pure ``run(state, params) -> (state, Trajectory)`` over ``n_steps`` steps.

    The loop is a ``lax.scan`` over saves of a ``lax.scan`` over
    ``save_every`` steps; with ``checkpoint=True`` each segment is wrapped in
    ``jax.checkpoint`` so reverse mode stores one state per save instead of
    one per step. Diagnostics (:mod:`jvortex.diagnostics`) are evaluated at
    every save.
    """
    n_steps = int(n_steps)
    save_every = n_steps if save_every is None else int(save_every)
    if n_steps < 1:
        raise ValueError(f"n_steps={n_steps!r}: must be >= 1")
    if save_every < 1 or n_steps % save_every:
        raise ValueError(f"save_every={save_every!r}: must be >= 1 and divide n_steps={n_steps}")
    step = make_step(config)
    velocity = _operators(config)[0]
    diagnostics = make_diagnostics(config.grid, velocity)

    def segment(state, params):
        def body(s, _):
            return step(s, params), None

        state, _ = jax.lax.scan(body, state, None, length=save_every)
        return state

    if checkpoint:
        segment = jax.checkpoint(segment)

    def run(state: State, params: Params):
        def outer(s, _):
            s = segment(s, params)
            d = diagnostics(s.omega, params.dt)
            return s, (s.t, s.omega if save_fields else None, d)

        state, (t, om, d) = jax.lax.scan(outer, state, None, length=n_steps // save_every)
        return state, Trajectory(t, om, d)

    return run


@functools.lru_cache(maxsize=32)
def _jitted_simulate(config, n_steps, save_every, save_fields, checkpoint):
    return jax.jit(make_simulate(config, n_steps, save_every, save_fields=save_fields, checkpoint=checkpoint))


def simulate(config: Config, state: State, params: Params, n_steps: int, save_every: int | None = None, *,
             save_fields: bool = True, checkpoint: bool = False):
    """Run ``n_steps`` steps (jitted, cached per configuration); see :func:`make_simulate`."""
    return _jitted_simulate(config, int(n_steps), None if save_every is None else int(save_every),
                            bool(save_fields), bool(checkpoint))(state, params)


def dt_limits(config: Config, omega, nu, u_inf=None, cfl: float = 0.5) -> dict:
    r"""The time-step limits (floats) for the vorticity ``omega``:

    * ``lagrangian``: :math:`C/\|\nabla u\|_\infty` (Lagrangian CFL number ``cfl``);
    * ``diffusion``: unbounded axes only, :math:`h^2/(d_u\nu)` (explicit
      Euler stability of each half step; infinite on periodic grids, where
      diffusion is exact);
    * ``stencil``: stencil remeshing only,
      :math:`0.9(M - \tfrac12)h/\max|u - \bar u|` so particles stay within
      ``max_shift`` :math:`M` cells of the common shift.
    """
    grid = config.grid
    if not (cfl > 0 and math.isfinite(cfl)):
        raise ValueError(f"cfl={cfl!r}: must be finite and > 0")
    if not (float(nu) > 0 and math.isfinite(float(nu))):
        raise ValueError(f"nu={nu!r}: must be finite and > 0")
    velocity, _, _, grad = _operators(config)
    omega = jnp.asarray(omega)
    # U_inf has no gradient and cancels in the stencil limit (the mean is removed): it changes no limit
    u = velocity(omega)
    limits = {}
    gmax = float(jnp.max(jnp.abs(grad(u))))
    limits["lagrangian"] = cfl / gmax if gmax > 0 else math.inf
    n_unb = sum(not p for p in grid.periodic)
    limits["diffusion"] = grid.h**2 / (n_unb * float(nu)) if n_unb else math.inf
    if config.remesh == "stencil":
        axes = tuple(range(1, u.ndim))
        dev = float(jnp.max(jnp.abs(u - jnp.mean(u, axis=axes, keepdims=True))))
        limits["stencil"] = 0.9 * (config.max_shift - 0.5) * grid.h / dev if dev > 0 else math.inf
    return limits


def stable_dt(config: Config, omega, nu, u_inf=None, cfl: float = 0.5) -> float:
    """The largest stable time step: the minimum of :func:`dt_limits`."""
    dt = min(dt_limits(config, omega, nu, u_inf, cfl).values())
    if not math.isfinite(dt):
        raise ValueError("stable_dt: the flow is at rest and diffusion is exact; choose dt yourself")
    return dt
