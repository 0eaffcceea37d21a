r"""The remeshed vortex particle step and its ``lax.scan`` drivers.

One step of :math:`\Delta t` (2-D and 3-D alike):

0. with free bodies (two-way coupling, :mod:`jvortex.bodies.coupling`): the collision
   forces at the poses of :math:`t^n` (:mod:`jvortex.bodies.collisions`), then the new
   body velocities from the projection of the flow onto rigid motions, gravity
   and buoyancy, and the collisions;
   with bodies: implicit Brinkman penalization at the bodies' poses at
   :math:`t^n`, :math:`\omega \leftarrow \omega + \nabla\times(u_\lambda - u)`,
   which also gives each body's force and torque (:mod:`jvortex.bodies.penalization`);
1. half a step of viscous diffusion on the grid, :math:`\omega \leftarrow e^{\nu\Delta t\Delta/2}\omega`;
2. particles are born on every node with the node's vorticity;
3. they are transported (and, in 3-D, stretched) by an explicit Runge-Kutta
   scheme whose every stage solves the velocity of the current particles on the
   grid, :math:`u = U_\infty + \nabla\times(-\Delta)^{-1}\omega`
   (:mod:`jvortex.core.transport`, :mod:`jvortex.core.poisson`);
4. they are remeshed onto the grid with a high-order kernel (:mod:`jvortex.core.remesh`);
5. the second half step of diffusion;
6. with an outflow band: damping of the vorticity that leaves the box
   (:mod:`jvortex.bodies.outflow`), its impulse kept in ``State.impulse_sink``;
7. free bodies move rigidly over the step, :math:`X^{n+1} = X^n + \Delta t V^n`,
   :math:`\theta^{n+1} = \theta^n + \Delta t\Omega^n`: their level sets are
   never advected, only re-evaluated at the accumulated pose.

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

from jvortex.bodies import collisions
from jvortex.bodies.motions import Kinematics, at, displacement, is_free, kinematics, level_set
from jvortex.bodies.coupling import mass_properties, project, update_velocity
from jvortex.core.diagnostics import impulse, make_diagnostics
from jvortex.core.grid import Grid
from jvortex.core.kernels import get_kernel
from jvortex.bodies.levelset import heaviside
from jvortex.core.operators import make_diffusion, make_gradient
from jvortex.bodies.outflow import damping_mask
from jvortex.bodies.penalization import grid_period, make_penalization
from jvortex.core.poisson import UNBOUNDED_ORDERS, make_velocity_solver
from jvortex.core.remesh import METHODS, make_remesher, stencil_overflow
from jvortex.core.transport import get_scheme, rk_transport

__all__ = [
    "Config",
    "Params",
    "State",
    "Trajectory",
    "make_params",
    "init_state",
    "check_bodies",
    "enforce_bodies",
    "make_step",
    "make_simulate",
    "simulate",
    "stable_dt",
    "dt_limits",
    "operators",
]


MEAN_FLOWS = ("fixed", "momentum")


@dataclasses.dataclass(frozen=True)
class Config:
    r"""Static configuration: everything that fixes shapes and code paths.

    Attributes:
      grid: the :class:`~jvortex.core.grid.Grid`.
      kernel: remeshing/interpolation kernel (``"m4p"``, ``"lambda42"``, ``"lambda64"``, ``"linear"``).
      scheme: time integrator (``"rk2"`` Heun, ``"rk4"``, ``"euler"``).
      remesh: ``"stencil"`` (scatter-free, default) or ``"scatter"``.
      max_shift: stencil form: the largest particle excursion in cells beyond
        the common shift; :func:`stable_dt` respects it and the step flags any
        overflow.
      poisson_order, poisson_sigma: regularisation of the unbounded Green's
        function: order (2-D: 2, 4, 6; 3-D: 2, 4; ``None``: the highest) and
        smoothing radius in grid spacings.
      smoothing: half-width :math:`\varepsilon/h` of the bodies' smoothed
        Heaviside :math:`\chi = H_\varepsilon(\phi)`, in grid spacings (>= 1).
      mask_shift: the mask is :math:`\chi = H_\varepsilon(\phi - s\varepsilon)`; the
        default ``s = 1`` puts its support inside the body (:math:`\phi > 0`),
        so that with :math:`\lambda\Delta t \gg 1` no-slip holds at the true
        surface and not :math:`\varepsilon` outside it (``s = 0``: the centred
        mask, whose body is effectively :math:`\approx\varepsilon` thicker; see
        the README's cylinder study).
      penalization_iterations: penalization updates per step (each one solves
        the velocity again); one is the standard scheme, more drive the slip
        inside the bodies geometrically to zero within the step.
      damping_width: outflow band in cells along every unbounded edge where
        vorticity is damped (:mod:`jvortex.bodies.outflow`); 0 for none.
      mean_flow: periodic boxes: ``"fixed"`` keeps the box-mean velocity at
        :math:`U_\infty` (zero net volume flux relative to it, like a closed
        vessel); ``"momentum"`` lets it absorb the free bodies' excess momentum
        so that :math:`\rho_f|\Omega|\bar u + \sum_i(\rho_i - \rho_f)|S_i|V_i`
        is conserved (a periodic suspension whose net weight is carried by the
        mean pressure gradient).
      collision_range: the range :math:`\varepsilon_c` of the collision force
        (:mod:`jvortex.bodies.collisions`) in grid spacings (>= 1).
      collision_stiffness: the coefficient :math:`c` of
        :math:`\kappa_{ij} = c\,v_{ij}^2` (:func:`jvortex.bodies.collisions.level_set_collisions`).
    """

    grid: Grid
    kernel: str = "m4p"
    scheme: str = "rk2"
    remesh: str = "stencil"
    max_shift: int = 2
    poisson_order: int | None = None
    poisson_sigma: float = 2.0
    smoothing: float = 1.5
    mask_shift: float = 1.0
    penalization_iterations: int = 1
    damping_width: int = 0
    mean_flow: str = "fixed"
    collision_range: float = 2.0
    collision_stiffness: float = collisions.LEVEL_SET_STIFFNESS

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
        if not (math.isfinite(self.smoothing) and self.smoothing >= 1.0):
            raise ValueError(f"smoothing={self.smoothing!r}: the smoothing half-width is in grid spacings and must be "
                             ">= 1 (a width below the grid spacing does not resolve the body's edge)")
        if not (math.isfinite(self.mask_shift) and 0.0 <= self.mask_shift <= 1.0):
            raise ValueError(f"mask_shift={self.mask_shift!r}: must be in [0, 1] (in units of the smoothing width)")
        if int(self.penalization_iterations) != self.penalization_iterations or self.penalization_iterations < 1:
            raise ValueError(f"penalization_iterations={self.penalization_iterations!r}: must be an integer >= 1")
        if int(self.damping_width) != self.damping_width:
            raise ValueError(f"damping_width={self.damping_width!r}: must be an integer number of cells")
        damping_mask(self.grid, self.damping_width)  # checks the width
        if self.mean_flow not in MEAN_FLOWS:
            raise ValueError(f"mean_flow={self.mean_flow!r}: allowed values are {MEAN_FLOWS}")
        if self.mean_flow == "momentum" and not self.grid.all_periodic:
            raise ValueError("mean_flow='momentum' needs a periodic grid (in an unbounded box the fluid at infinity "
                             "takes the momentum)")
        if not (math.isfinite(self.collision_range) and self.collision_range >= 1.0):
            raise ValueError(f"collision_range={self.collision_range!r}: the collision range is in grid spacings and "
                             "must be >= 1 (a range below the grid spacing is not resolved)")
        if not (math.isfinite(self.collision_stiffness) and self.collision_stiffness > 0):
            raise ValueError(f"collision_stiffness={self.collision_stiffness!r}: must be finite and > 0")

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
    r"""Differentiable parameters (a pytree of arrays).

    Attributes:
      nu: kinematic viscosity (> 0).
      dt: time step (> 0).
      u_inf: free-stream velocity, shape ``(ndim,)``.
      lam: penalization parameter :math:`\lambda` (> 0; ``None`` without bodies).
      bodies: a tuple of :class:`~jvortex.bodies.motions.Body` (shapes and motions
        are pytrees: their parameters are differentiable leaves; a
        :class:`~jvortex.bodies.motions.Free` motion gives a free body's initial
        conditions and density).
      gravity: the acceleration of gravity ``(ndim,)`` acting on free bodies
        (less buoyancy: :mod:`jvortex.bodies.coupling`).
    """

    nu: Any
    dt: Any
    u_inf: Any
    lam: Any = None
    bodies: tuple = ()
    gravity: Any = None


@_pytree
@dataclasses.dataclass(frozen=True)
class State:
    """The evolving state.

    Attributes:
      omega: grid vorticity.
      t, step: time and step count.
      overflow: whether a stencil remesh ever overflowed ``max_shift``.
      forces, torques: each body's hydrodynamic force ``(n_bodies, d)`` and
        torque (2-D: ``(n_bodies,)``) from the last step's penalization, at the
        time ``t - dt`` (:mod:`jvortex.bodies.penalization`).
      impulse_sink: the impulse removed by outflow damping so far, ``(d,)``.
      kinematics: every body's pose and velocity at ``t``
        (:class:`~jvortex.bodies.motions.Kinematics`); it drives the free bodies.
      kappa: the collision stiffness of each pair ``(n_bodies, n_bodies)``,
        frozen while the pair is in range (:mod:`jvortex.bodies.collisions`).
      drift: the change of the box-mean velocity (``mean_flow="momentum"``), ``(d,)``.
    """

    omega: Any
    t: Any
    step: Any
    overflow: Any
    forces: Any
    torques: Any
    impulse_sink: Any
    kinematics: Any = None
    kappa: Any = None
    drift: Any = None


@_pytree
@dataclasses.dataclass(frozen=True)
class Trajectory:
    """What :func:`simulate` saves.

    ``t``, ``omega`` and ``diagnostics`` every ``save_every`` steps (leading
    axis: save index); ``history`` every step (leading axis: step): ``t``
    (after the step), ``force`` and ``torque`` per body (at ``t - dt``, see
    :class:`State`) and ``impulse``, the vortical impulse including what the
    outflow removed (:func:`jvortex.core.diagnostics.impulse_force`).
    """

    t: Any
    omega: Any
    diagnostics: Any
    history: Any = None


def _is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


DEFAULT_LAMBDA = 1e8


def make_params(nu, dt, u_inf=None, *, ndim: int = 2, dtype=None, bodies=(), lam=None, gravity=None) -> Params:
    r"""Build :class:`Params`, checking concrete values.

    ``lam`` defaults to :data:`DEFAULT_LAMBDA` (``1e8``) when there are
    bodies: with the implicit update any :math:`\lambda\Delta t \gg 1` makes
    the velocity rigid inside the body.

    ``gravity`` (default zero) is the acceleration of gravity on free bodies.

    Raises:
      ValueError: for non-positive or non-finite ``nu``, ``dt`` or ``lam``, a
        ``u_inf`` or ``gravity`` of the wrong length, ``bodies`` that are not
        bodies, or a free body whose density is not finite and > 0.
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
    if _is_concrete(u_inf) and not np.all(np.isfinite(np.asarray(u_inf))):
        raise ValueError(f"u_inf={u_inf!r}: must be finite")
    from jvortex.bodies.motions import Body

    bodies = tuple(bodies)
    for i, b in enumerate(bodies):
        if not isinstance(b, Body):
            raise ValueError(f"bodies[{i}]={b!r}: expected a jvortex.Body")
        if is_free(b) and _is_concrete(b.motion.density):
            rho = np.asarray(b.motion.density, dtype=float)
            if not (np.all(np.isfinite(rho)) and np.all(rho > 0)):
                raise ValueError(f"bodies[{i}].motion.density={b.motion.density!r}: the density ratio rho_s/rho_f "
                                 "must be finite and > 0 (it fixes the mass, which must be positive)")
    gravity = jnp.zeros(ndim, dtype) if gravity is None else jnp.asarray(gravity, dtype)
    if gravity.shape != (ndim,):
        raise ValueError(f"gravity={gravity!r}: expected shape ({ndim},)")
    if _is_concrete(gravity) and not np.all(np.isfinite(np.asarray(gravity))):
        raise ValueError(f"gravity={gravity!r}: must be finite")
    if bodies and lam is None:
        lam = DEFAULT_LAMBDA
    if lam is not None:
        if _is_concrete(lam):
            arr = np.asarray(lam)
            if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
                raise ValueError(f"lam={lam!r}: the penalization parameter must be finite and > 0")
        lam = jnp.asarray(lam, dtype)
    return Params(jnp.asarray(nu, dtype), jnp.asarray(dt, dtype), u_inf, lam, bodies, gravity)


MIN_POINTS_ACROSS = 8
EDGE_LAYERS = 4


def check_bodies(config: Config, bodies, t: float = 0.0, kin=None):
    """Check concrete bodies against the grid at time ``t`` (free bodies at the poses ``kin``).

    Raises:
      ValueError: for a body that reaches the edge of the box (its mask must
        vanish on the outer :data:`EDGE_LAYERS` node layers of unbounded axes,
        which the finite-difference curl reads through its extrapolated
        ghosts; along periodic axes bodies see their nearest image and may
        cross the edge),
        one thinner than :data:`MIN_POINTS_ACROSS` grid points (twice its
        largest inscribed radius, ``2 max phi``, divided by ``h``), free
        bodies whose centroid is not their origin, or bodies that overlap.
    """
    grid = config.grid
    x = np.stack(grid.mesh(), axis=-1)
    eps = config.smoothing * grid.h
    support = (config.mask_shift - 1) * eps  # the mask is > 0 where phi > support
    k = EDGE_LAYERS
    kin = kinematics(bodies, t) if kin is None else kin
    phis = []
    for i, b in enumerate(bodies):
        b = at(b, kin, i, t)
        phi = np.asarray(level_set(b, jnp.asarray(x), t, grid_period(grid)))
        phis.append(phi)
        axes = [a for a in range(grid.ndim) if not grid.periodic[a]]
        edge = np.concatenate([np.concatenate([np.moveaxis(phi, a, 0)[:k].ravel(), np.moveaxis(phi, a, 0)[-k:].ravel()])
                               for a in axes]) if axes else np.zeros(0)
        if np.any(edge > support):
            what = "free body" if is_free(b) else "body"
            raise ValueError(f"bodies[{i}]: the {what} reaches the edge of the box (its mask is nonzero within "
                             f"{k} nodes of the boundary: level set {edge.max():.3g} > {support:.3g}); move it "
                             "inside or enlarge the grid")
        if is_free(b):
            H = np.asarray(heaviside(phi, eps))
            r = np.asarray(displacement(jnp.asarray(x), kin.position[i], grid_period(grid)))
            c = (H[..., None] * r).reshape(-1, grid.ndim).sum(0) / H.sum()
            if np.linalg.norm(c) > 0.1 * grid.h:
                raise ValueError(f"bodies[{i}]: a free body rotates about its origin, but its centroid is "
                                 f"{np.linalg.norm(c):.3g} away from it; shift the shape so that its centroid "
                                 "is the origin (shapes.Transformed)")
    for i in range(len(bodies)):
        for j in range(i + 1, len(bodies)):
            if not (is_free(bodies[i]) or is_free(bodies[j])):
                continue  # prescribed bodies may overlap (walls meeting across a periodic edge)
            both = (phis[i] > 0) & (phis[j] > 0)
            if np.any(both):
                raise ValueError(f"bodies[{i}] and bodies[{j}] overlap at t = {t:g} ({int(both.sum())} nodes are "
                                 "inside both); separate them")
    for i, b in enumerate(bodies):
        phi = phis[i]
        across = 2 * float(phi.max()) / grid.h
        if across < MIN_POINTS_ACROSS * (1 - 1e-9):  # round-off must not refuse exactly 8
            raise ValueError(f"bodies[{i}]: only {across:.3g} grid points across the body (twice its inscribed "
                             f"radius over h = {grid.h:.3g}); at least {MIN_POINTS_ACROSS} are needed to resolve it")


def init_state(config: Config, omega, t: float = 0.0, bodies=()) -> State:
    """Initial :class:`State` from a grid vorticity field.

    ``bodies`` (those of the :class:`Params` the state will be stepped with)
    size the force arrays and are checked against the grid
    (:func:`check_bodies`).

    Raises:
      ValueError: if ``omega`` has the wrong shape, a non-float dtype, or
        non-finite values, or a body does not fit the grid.
    """
    if not hasattr(omega, "shape") or not hasattr(omega, "dtype"):
        omega = np.asarray(omega)
    if tuple(omega.shape) != config.omega_shape:
        raise ValueError(f"omega.shape={tuple(omega.shape)!r}: expected {config.omega_shape!r} for this grid")
    if not jnp.issubdtype(omega.dtype, jnp.floating):
        raise ValueError(f"omega.dtype={omega.dtype}: expected a floating dtype (float32 or float64)")
    omega = jnp.asarray(omega)
    if _is_concrete(omega) and not np.all(np.isfinite(np.asarray(omega))):
        raise ValueError("omega: contains non-finite values (NaN or inf)")
    bodies = tuple(bodies)
    if all(_is_concrete(leaf) for leaf in jax.tree_util.tree_leaves(bodies)):
        check_bodies(config, bodies, t)
    n, nd = len(bodies), config.ndim
    kin = kinematics(bodies, t, omega.dtype)
    if not n:
        kin = Kinematics(jnp.zeros((0, nd), omega.dtype), jnp.zeros(0, omega.dtype), jnp.zeros((0, nd), omega.dtype),
                         jnp.zeros(0, omega.dtype))
    return State(omega, jnp.asarray(t, omega.dtype), jnp.asarray(0, jnp.int32), jnp.asarray(False),
                 jnp.zeros((n, nd), omega.dtype), jnp.zeros((n,) if nd == 2 else (n, 3), omega.dtype),
                 jnp.zeros(nd if nd == 2 else 3, omega.dtype), kin, jnp.zeros((n, n), omega.dtype),
                 jnp.zeros(nd, omega.dtype))


def operators(config: Config):
    """The grid operators of ``config``: ``(velocity, remesher, diffuse, gradient)``, cached per configuration
    and precision (``jax_enable_x64``), so that a float64 run never reuses constants rounded for float32."""
    return _build_operators(config, bool(jax.config.jax_enable_x64))


@functools.lru_cache(maxsize=64)
def _build_operators(config: Config, x64: bool):
    grid = config.grid
    # the builders precompute constants (Green's functions, stencils): do that eagerly even when the first
    # call comes from inside a user's jit
    with jax.ensure_compile_time_eval():
        velocity = make_velocity_solver(grid, config.poisson_order, config.poisson_sigma)
        remesher = make_remesher(grid, config.kernel, config.remesh, config.max_shift)
        return velocity, remesher, make_diffusion(grid), make_gradient(grid)


def make_step(config: Config):
    r"""Return the pure ``step(state, params) -> state`` for ``config``: one step of :math:`\Delta t`.

    The splitting of the module docstring (remeshed vortex method: Cottet & Koumoutsakos 2000;
    penalization in vorticity form: Coquerelle & Cottet 2008): with free bodies, their
    collision, projection and gravity update (:mod:`jvortex.bodies.coupling`); with bodies,
    ``config.penalization_iterations`` updates
    :math:`\omega \leftarrow \omega + \nabla\times(u_\lambda - u)` at the poses of :math:`t^n`
    (the forces summed over the updates, their inertia terms counted once);
    :math:`\omega \leftarrow e^{\nu\Delta t\Delta/2}\omega`;
    Runge-Kutta transport of particles born on the nodes, every stage remeshing them and solving
    :math:`u = U_\infty + \nabla\times(-\Delta)^{-1}\omega` on the grid (3-D: with stretching
    :math:`(\omega\cdot\nabla)u`); remeshing; the second half diffusion; the outflow damping (its
    impulse added to ``impulse_sink``); free bodies' poses :math:`X^{n+1} = X^n + \Delta t V^n`.
    The stencil remesher's overflow of every stage is ORed into ``State.overflow``; non-finite
    displacements make the vorticity NaN rather than being dropped.

    Raises:
      ValueError: (while tracing) for a ``u_inf`` of the wrong shape, bodies without ``lam``, a
        state whose force arrays do not match ``params.bodies``, or free bodies with more than one
        penalization update per step.
    """
    grid = config.grid
    velocity, rm, diffuse, grad = operators(config)
    nd = grid.ndim
    stencil = config.remesh == "stencil"
    penalize = make_penalization(grid, config.smoothing, config.mask_shift)
    mask = damping_mask(grid, config.damping_width)
    mesh = grid.mesh()
    eps = config.smoothing * grid.h
    vol = grid.cell_volume
    box_volume = float(np.prod(grid.length))
    period = grid_period(grid)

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
        omega = state.omega
        bodies = tuple(params.bodies)
        if bodies and params.lam is None:
            raise ValueError("params.lam is None but params.bodies is not empty: build Params with make_params(..., "
                             "bodies=..., lam=...)")
        if jnp.shape(state.forces)[0] != len(bodies):
            raise ValueError(f"state.forces has {jnp.shape(state.forces)[0]} bodies but params.bodies has "
                             f"{len(bodies)}: build the state with init_state(config, omega, bodies=params.bodies)")
        forces, torques = state.forces, state.torques
        kin = state.kinematics
        U = params.u_inf.astype(omega.dtype) + state.drift
        free = [is_free(b) for b in bodies]
        bodies = tuple(at(b, kin, i, state.t) for i, b in enumerate(bodies))
        u0 = None
        if any(free):
            if config.penalization_iterations != 1:
                raise ValueError(f"penalization_iterations={config.penalization_iterations}: free bodies need one "
                                 "penalization update per step (the projection coupling of jvortex.bodies.coupling assumes it)")
            u0 = velocity(omega) + U.reshape((nd,) + (1,) * nd)
            bodies, kin, forces, torques, kappa, drift, phis = free_update(u0, bodies, free, kin, state, params, dt)
        else:
            kappa, drift, phis = state.kappa, state.drift, None
        if bodies:
            for k in range(config.penalization_iterations):
                if k or u0 is None:
                    u0 = velocity(omega) + U.reshape((nd,) + (1,) * nd)
                d_omega, f, m = penalize(u0, bodies, state.t, params.lam, dt, inertia=k == 0, phis=phis)
                if any(free):  # free bodies report the force from their momentum balance (free_update)
                    keep = jnp.asarray(free)
                    f = jnp.where(keep[:, None], forces, f)
                    m = jnp.where(keep.reshape((-1,) + (1,) * (m.ndim - 1)), torques, m)
                forces, torques = (f, m) if k == 0 else (forces + f, torques + m)
                omega = omega + d_omega
        omega = diffuse(omega, half_nu_dt)
        u_mean = U
        flags = []  # stencil overflow of every remeshed stage (collected while tracing)

        def rates(disp, q):
            if stencil:
                flags.append(stencil_overflow(grid, disp, config.max_shift))
            w = rm.remesh(q, disp)
            u, s = field_rates(w, u_mean)
            return rm.interpolate(u, disp), (None if s is None else rm.interpolate(s, disp))

        disp, q = rk_transport(rates, omega, dt, config.scheme, field_rates(omega, u_mean))
        overflow = state.overflow
        if stencil:
            for flag in flags + [stencil_overflow(grid, disp, config.max_shift)]:
                overflow = overflow | flag
        omega = diffuse(rm.remesh(q, disp), half_nu_dt)
        sink = state.impulse_sink
        if mask is not None:
            damped = omega * jnp.asarray(mask, omega.dtype)
            sink = sink + impulse(grid, omega - damped)
            omega = damped
        # non-finite positions would be dropped silently by index-based remeshing: propagate them
        omega = jnp.where(jnp.isfinite(jnp.sum(disp)), omega, jnp.nan)
        t_new = state.t + dt
        kin = advance_kinematics(kin, params.bodies, free, dt, t_new)
        return State(omega, t_new, state.step + 1, overflow, forces, torques, sink, kin, kappa, drift)

    def free_update(u, bodies, free, kin, state, params, dt):
        """Collisions, projection, gravity: the free bodies' velocities for this step (jvortex.bodies.coupling).

        Also returns the level sets at the step's poses, which the penalization reuses (the velocity
        update does not move the bodies within the step's start).
        """
        dtype = u.dtype
        x = jnp.stack([jnp.asarray(m, dtype) for m in mesh], axis=-1)
        g = jnp.zeros(nd, dtype) if params.gravity is None else params.gravity.astype(dtype)
        phis = [level_set(b, x, state.t, period) for b in bodies]
        acc, ang, kappa = collide(phis, bodies, free, kin, state.kappa, x, g)
        # each body's share of the penalization, w_i = l chi_i / (1 + l sum chi) with l = lambda dt: where the
        # penalization makes the flow rigid (essentially the indicator of phi > 0). Projecting with it makes the
        # fluid's force on the body the penalization's momentum exchange (jvortex.bodies.coupling)
        ldt = params.lam.astype(dtype) * dt
        chis = [heaviside(phi - config.mask_shift * eps, eps) for phi in phis]
        den = 1 + ldt * sum(chis)
        V, W = kin.velocity, kin.angular_velocity
        Vn, Wn, F, T = [], [], [], []
        drift = state.drift
        for i, (b, phi) in enumerate(zip(bodies, phis)):
            if not free[i]:
                Vn.append(V[i]), Wn.append(W[i]), F.append(state.forces[i]), T.append(state.torques[i])
                continue
            r = displacement(x, kin.position[i], period)
            chi = ldt * chis[i] / den
            Vp, Wp = project(u, chi, r, vol)
            rho = jnp.asarray(b.motion.density).astype(dtype)
            v, w = update_velocity(V[i], W[i], Vp, Wp if nd == 2 else 0.0 * W[i], rho, g, dt, acc[i], ang[i])
            v, w = v.astype(dtype), jnp.asarray(w).astype(dtype)
            area, polar = mass_properties(heaviside(phi, eps), r, vol)
            # the fluid's force on the body: its momentum balance less gravity, buoyancy and collisions (rho_f = 1)
            F.append(rho * area * ((v - V[i]) / dt - acc[i]) - (rho - 1) * area * g)
            T.append(rho * polar * ((w - W[i]) / dt - ang[i]) if nd == 2 else jnp.zeros(3, dtype))
            if config.mean_flow == "momentum":
                # the box takes -(rho - 1)|S| dV with the area |S| = int H of the body's mass, so that
                # int u + sum (rho_i - 1)|S_i| V_i is conserved. (The projection weight's area int w counts the
                # nodes inside the body and jumps by whole cells as the body crosses the grid.)
                drift = drift - (rho - 1) * area * (v - V[i]) / box_volume
            Vn.append(v), Wn.append(w)
        kin = Kinematics(kin.position, kin.angle, jnp.stack(Vn), jnp.stack(Wn))
        bodies = tuple(at(b, kin, i, state.t) for i, b in enumerate(params.bodies))
        F, T = jnp.stack(F).astype(dtype), jnp.stack(T).astype(dtype)
        return bodies, kin, F, T, kappa, drift.astype(dtype), phis

    def collide(phis, bodies, free, kin, kappa, x, g):
        n = len(bodies)
        if n < 2:
            return jnp.zeros((n, nd), x.dtype), jnp.zeros(n, x.dtype), kappa
        rho = [b.motion.density if f else None for b, f in zip(bodies, free)]
        acc, ang, kappa = collisions.level_set_collisions(phis, tuple(free), kin, kappa, x, vol, grid.h, period,
                                                          config.collision_range * grid.h, config.collision_stiffness,
                                                          config.smoothing * grid.h, rho, g)
        return acc.astype(x.dtype), ang.astype(x.dtype), kappa

    return step


def advance_kinematics(kin: Kinematics, bodies, free, dt, t_new) -> Kinematics:
    r"""Free bodies move rigidly over the step (:math:`X \mathrel{+}= \Delta t V`, :math:`\theta \mathrel{+}= \Delta t\Omega`); prescribed ones are read at ``t_new``."""
    if not bodies:
        return kin
    now = kinematics(tuple(bodies), t_new, kin.position.dtype)
    pick = jnp.asarray(free)
    X = jnp.where(pick[:, None], kin.position + dt * kin.velocity, now.position)
    th = jnp.where(pick, kin.angle + dt * kin.angular_velocity, now.angle)
    V = jnp.where(pick[:, None], kin.velocity, now.velocity)
    W = jnp.where(pick, kin.angular_velocity, now.angular_velocity)
    return Kinematics(X, th, V, W)


def enforce_bodies(config: Config, state: State, params: Params, iterations: int = 30) -> State:
    r"""Make the flow rigid inside the bodies at ``state.t`` without advancing time.

    Repeats the penalization update
    :math:`\omega \leftarrow \omega + \nabla\times(u_\lambda - u)` with
    :math:`\lambda\Delta t\to\infty` ``iterations`` times. One update leaves a
    slip of about half the removed one (only the solenoidal part of
    :math:`u_\lambda - u` changes the velocity), so the slip falls
    geometrically. This is the vortex sheet that an impulsive start creates at
    :math:`t = 0^+`: starting from it, the first steps do not spend their force on
    the start's added-mass impulse. The force arrays are left unchanged.
    """
    velocity = operators(config)[0]
    penalize = make_penalization(config.grid, config.smoothing, config.mask_shift)
    nd = config.ndim
    omega = state.omega
    big = jnp.asarray(1e12, omega.dtype)
    one = jnp.asarray(1.0, omega.dtype)
    bodies = tuple(at(b, state.kinematics, i, state.t) for i, b in enumerate(params.bodies))
    U = params.u_inf.astype(omega.dtype) + state.drift
    for _ in range(int(iterations)):
        u = velocity(omega) + U.reshape((nd,) + (1,) * nd)
        d_omega, _, _ = penalize(u, bodies, state.t, big, one)
        omega = omega + d_omega
    return dataclasses.replace(state, omega=omega)


def make_simulate(config: Config, n_steps: int, save_every: int | None = None, *, save_fields: bool = True,
                  checkpoint=None, truncate: int | None = None):
    r"""Return the pure ``run(state, params) -> (state, Trajectory)`` over ``n_steps`` steps.

    The loop is a nest of ``lax.scan``s over blocks of steps: the block
    lengths are ``save_every`` (diagnostics, :mod:`jvortex.core.diagnostics`, and
    the saved fields at the end of each), the checkpoint segments and the
    truncation window, sorted; each block is a scan over blocks of the next
    smaller length, the innermost a scan over steps.

    Args:
      checkpoint: what reverse mode recomputes instead of storing
        (:class:`Checkpointing`, which also gives the memory model):

        * ``None`` / ``False`` (default): nothing; reverse mode stores every
          step's residuals (memory :math:`\propto` ``n_steps``);
        * ``True``: each save segment of ``save_every`` steps (as in earlier
          versions);
        * an ``int`` :math:`s`: segments of :math:`s` steps (``1``: every step);
          stored: :math:`T/s` states plus one segment's residuals;
        * ``"nested"``: two checkpointed levels chosen by
          :meth:`Checkpointing.nested` (:math:`O(\sqrt T)` states);
        * ``"binomial"``: every level of a recursive splitting of ``n_steps``
          by its prime factors (:meth:`Checkpointing.binomial`; recursive
          bisection when ``n_steps`` is a power of two);
        * a tuple of ints or a :class:`Checkpointing`: explicit segment
          lengths, innermost first.

        Checkpointing changes only what is stored: values and gradients are
        those of the plain loop (to round-off, ``tests/test_checkpoint.py``).
        Recommended for long rollouts: ``checkpoint=1``. On the 256^2
        cylinder wake (float32; ``jvortex bench grad-memory``, ``grad-cost``)
        the 2,000-step gradient then needs 557 MiB of temporaries (1.35 GiB
        peak RSS for the whole process) against 47 GiB without
        checkpointing, and ``value_and_grad`` costs 3.9 forward evaluations
        (T = 100; 3.8 without checkpointing); ``"nested"`` needs 80 MiB at
        4.7.
      truncate: ``K`` for truncated backpropagation through time: the
        gradient is cut (``stop_gradient`` on the whole state) at ``K``,
        ``2K``, ... steps after the start, so a derivative sees only the steps
        since the last cut (the parameters still act on every step). The
        values are unchanged; ``None`` (default) cuts nothing.

    Raises:
      ValueError: for ``n_steps < 1``, and for block lengths that do not nest:
        ``save_every``, every checkpoint segment and ``truncate`` must divide
        ``n_steps`` and, of any two of them, the smaller must divide the larger.
        There is no remainder segment: the error names the lengths and the
        nearest lengths that divide ``n_steps``.
    """
    plan = checkpoint_plan(n_steps, save_every, checkpoint, truncate)  # checks n_steps, save_every too
    n_steps = int(n_steps)
    save_every = n_steps if save_every is None else int(save_every)
    if truncate is not None:
        truncate = int(truncate)
    sizes = _block_sizes(n_steps, save_every, plan.segments, truncate)
    ckpt = set(plan.segments)
    step = make_step(config)
    velocity = operators(config)[0]
    diagnostics = make_diagnostics(config.grid, velocity)
    grid = config.grid

    def one_step(s, params):
        s = step(s, params)
        record = {"t": s.t, "force": s.forces, "torque": s.torques,
                  "impulse": impulse(grid, s.omega) + s.impulse_sink,
                  "position": s.kinematics.position, "angle": s.kinematics.angle,
                  "velocity": s.kinematics.velocity, "angular_velocity": s.kinematics.angular_velocity}
        return s, jax.tree_util.tree_map(lambda a: a[None], record)

    def flatten(tree):
        return jax.tree_util.tree_map(lambda a: a.reshape((a.shape[0] * a.shape[1],) + a.shape[2:]), tree)

    def cut(s, start):
        # stop the gradient at a window's start, except at the run's start (the initial state keeps its gradient)
        keep = s.step == start
        return jax.tree_util.tree_map(lambda x: jnp.where(keep, x, jax.lax.stop_gradient(x)), s)

    def make_block(i):
        size = sizes[i]
        inner = make_block(i - 1) if i else None
        reps = size // sizes[i - 1] if i else 1

        def block(s, params, start):
            if truncate is not None and size == truncate:
                s = cut(s, start)
            if inner is None:
                s, hist = one_step(s, params)
                saves = None
            else:
                s, (hist, saves) = jax.lax.scan(lambda c, _: inner(c, params, start), s, None, length=reps)
                hist = flatten(hist)
                saves = None if saves is None else flatten(saves)
            if size == save_every:
                saves = {"t": s.t[None], "omega": s.omega[None] if save_fields else None,
                         "diagnostics": jax.tree_util.tree_map(lambda a: a[None], diagnostics(s.omega, params.dt))}
            return s, (hist, saves)

        if size in ckpt:
            # inside a scan, the recomputation cannot be merged with the forward pass: prevent_cse is not needed
            block = jax.checkpoint(block, prevent_cse=size == n_steps)
        return block

    top = make_block(len(sizes) - 1)

    def run(state: State, params: Params):
        state, (hist, saves) = top(state, params, state.step)
        return state, Trajectory(saves["t"], saves["omega"], saves["diagnostics"], hist)

    return run


@functools.lru_cache(maxsize=32)
def _jitted_simulate(config, n_steps, save_every, save_fields, checkpoint, truncate=None, x64=False):
    return jax.jit(make_simulate(config, n_steps, save_every, save_fields=save_fields, checkpoint=checkpoint,
                                 truncate=truncate))


def simulate(config: Config, state: State, params: Params, n_steps: int, save_every: int | None = None, *,
             save_fields: bool = True, checkpoint=None, truncate: int | None = None):
    """Run ``n_steps`` steps (jitted, cached per configuration); see :func:`make_simulate`."""
    n_steps = int(n_steps)
    save_every = None if save_every is None else int(save_every)
    # resolved first: the cache key is the explicit (hashable) plan, and bad input gets make_simulate's errors
    plan = checkpoint_plan(n_steps, save_every, checkpoint, truncate)
    return _jitted_simulate(config, n_steps, save_every, bool(save_fields), plan,
                            None if truncate is None else int(truncate), bool(jax.config.jax_enable_x64))(state, params)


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
    velocity, _, _, grad = operators(config)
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
    r"""The largest stable time step: the minimum of :func:`dt_limits`,
    :math:`\Delta t = \min\big(C/\|\nabla u\|_\infty,\ h^2/(d_u\nu),\ 0.9(M - \tfrac12)h/\max|u - \bar u|\big)`
    (the last two only where they apply).

    Raises:
      ValueError: when every limit is infinite (a flow at rest on a periodic grid).
    """
    dt = min(dt_limits(config, omega, nu, u_inf, cfl).values())
    if not math.isfinite(dt):
        raise ValueError("stable_dt: the flow is at rest and diffusion is exact; choose dt yourself")
    return dt


# ----------------------------------------------------------------- checkpointed rollouts
#: Residuals of one step's reverse mode, in state-sized arrays, that the memory model of
#: :class:`Checkpointing` assumes when choosing the ``"nested"`` levels. Measured with
#: ``memory_analysis()`` (``jvortex bench grad-memory``) on the unbounded cylinder wake step (float32,
#: RK2, M4', stencil remeshing, 2 penalization updates), as the temporaries of a gradient with
#: ``checkpoint=1`` less one state per step: ~240 at 128^2 and ~230 at 256^2 (before the stencil
#: remesh had its own derivative rules: ~1,000 and ~290).
STEP_RESIDUALS = 250


def _divisors(n: int) -> list[int]:
    small = [d for d in range(1, int(math.isqrt(n)) + 1) if n % d == 0]
    return sorted(set(small + [n // d for d in small]))


def _prime_factors(n: int) -> list[int]:
    out, p = [], 2
    while p * p <= n:
        while n % p == 0:
            out.append(p)
            n //= p
        p += 1
    return out + ([n] if n > 1 else [])


def _nearest_divisors(k: int, n: int) -> str:
    d = _divisors(n)
    below = max((x for x in d if x <= k), default=None)
    above = min((x for x in d if x >= k), default=None)
    return " or ".join(str(x) for x in sorted({below, above} - {None}))


@dataclasses.dataclass(frozen=True)
class Checkpointing:
    r"""A checkpointing plan for reverse mode through a rollout (:func:`make_simulate`).

    ``segments`` are the lengths, in steps and innermost first, of the blocks
    wrapped in ``jax.checkpoint``: each divides the next and ``n_steps``; a
    segment of length 1 checkpoints every step. Reverse mode then stores the
    state at the start of every block of the outermost level, recomputes one
    block at a time to get the states of the next level, and so on down to the
    innermost segment, whose steps' residuals are stored while it is
    differentiated. With segments :math:`c_1 < \dots < c_K` and
    :math:`c_{K+1} = T` (``n_steps``) the peak is

    .. math::  M \approx \sum_{k=1}^{K} \frac{c_{k+1}}{c_k} + R\,c_1

    state-sized arrays, :math:`R` the residuals of one step
    (:data:`STEP_RESIDUALS`), against :math:`R\,T` without checkpointing; each
    level costs one more forward evaluation of the rollout (the recomputation).
    One level of :math:`s \approx \sqrt{T/R}` gives :math:`M \approx 2\sqrt{RT}`
    at one recomputation; two levels (:meth:`nested`) about
    :math:`3(RT)^{1/3}`, or :math:`2\sqrt T + R` with :math:`c_1 = 1`; the
    recursive splitting of :meth:`binomial` :math:`O(\log T)` states at
    :math:`O(\log T)` recomputations (Griewank & Walther 2000, "Algorithm 799:
    revolve", ACM TOMS 26, whose optimal binomial schedule this simple nested
    form approaches but does not reach).

    There is no remainder segment: a length that does not divide ``n_steps``
    (or does not nest with ``save_every`` and ``truncate``) is refused with the
    nearest lengths that do.
    """

    segments: tuple = ()

    def __post_init__(self):
        segs = tuple(self.segments)
        for s in segs:
            if isinstance(s, bool) or int(s) != s or s < 1:
                raise ValueError(f"Checkpointing.segments={self.segments!r}: every segment length must be an "
                                 "integer >= 1 (steps)")
        segs = tuple(int(s) for s in segs)
        for a, b in zip(segs, segs[1:]):
            if not (a < b and b % a == 0):
                raise ValueError(f"Checkpointing.segments={self.segments!r}: segment lengths must increase, each "
                                 f"dividing the next ({a} and {b} do not)")
        object.__setattr__(self, "segments", segs)

    def peak_states(self, n_steps: int, step_residuals: float = STEP_RESIDUALS) -> float:
        """The memory model above: state-sized arrays held at once by reverse mode over ``n_steps``."""
        segs = [s for s in self.segments if s < n_steps] + [int(n_steps)]
        if len(segs) == 1:
            return step_residuals * n_steps
        return sum(b / a for a, b in zip(segs, segs[1:])) + step_residuals * segs[0]

    @property
    def recomputations(self) -> int:
        """Extra forward evaluations of the rollout in reverse mode (one per level)."""
        return len(self.segments)

    @classmethod
    def nested(cls, n_steps: int, save_every: int | None = None, truncate: int | None = None,
               step_residuals: float = STEP_RESIDUALS) -> "Checkpointing":
        r"""Two checkpointed levels :math:`c_1 \mid c_2 \mid T` minimising :meth:`peak_states`.

        Among the pairs that nest with ``save_every`` and ``truncate``; with
        :data:`STEP_RESIDUALS` in the hundreds this checkpoints every step
        (:math:`c_1 = 1`) inside segments of :math:`c_2 \approx \sqrt T`.
        Falls back to one level when ``n_steps`` has no such pair (a prime).
        """
        n = int(n_steps)
        fixed = _fixed_sizes(n, save_every, truncate)
        best = None
        for c2 in _divisors(n):
            if c2 >= n:
                continue
            for c1 in _divisors(c2):
                segs = (c1, c2) if c1 < c2 else (c2,)
                if not _nests(set(segs) | fixed):
                    continue
                plan = cls(segs)
                key = (plan.peak_states(n, step_residuals), -len(segs) if c1 < c2 else 0)
                if best is None or key < best[0]:
                    best = (key, plan)
        return best[1] if best else cls(())

    @classmethod
    def binomial(cls, n_steps: int, save_every: int | None = None, truncate: int | None = None) -> "Checkpointing":
        r"""Every level of the splitting of ``n_steps`` by its prime factors, smallest first.

        Between the fixed block lengths (1, ``truncate``, ``save_every``,
        ``n_steps``) each ratio is split into its prime factors, so
        ``n_steps = 2000 = 2^4 5^3`` gives segments 1, 2, 4, 8, 16, 80, 400
        (with the step itself checkpointed): a recursive bisection for powers of
        two, :math:`\sum p_i + R` stored states, one recomputation per level.
        A prime ``n_steps`` degenerates to checkpointing every step.
        """
        n = int(n_steps)
        fixed = sorted(_fixed_sizes(n, save_every, truncate) | {1})
        if not _nests(set(fixed)):
            raise ValueError(_nest_error(n, save_every, truncate, ()))
        segs = []
        for a, b in zip(fixed, fixed[1:]):
            size = a
            segs.append(size)
            for p in _prime_factors(b // a)[:-1]:
                size *= p
                segs.append(size)
        return cls(tuple(s for s in sorted(set(segs)) if s < n))


def _fixed_sizes(n, save_every, truncate) -> set:
    out = {n}
    if save_every is not None:
        out.add(int(save_every))
    if truncate is not None:
        out.add(int(truncate))
    return out


def _nests(sizes) -> bool:
    s = sorted(sizes)
    return all(b % a == 0 for a, b in zip(s, s[1:]))


def _nest_error(n, save_every, truncate, segments) -> str:
    parts = [f"n_steps={n}", f"save_every={save_every}"] + ([f"truncate={truncate}"] if truncate is not None else [])
    if segments:
        parts.append(f"checkpoint segments {tuple(segments)}")
    return ("block lengths do not nest (" + ", ".join(parts) + "): of any two, the smaller must divide the larger "
            "(there is no remainder segment)")


def checkpoint_plan(n_steps: int, save_every: int | None = None, checkpoint=None,
                    truncate: int | None = None) -> Checkpointing:
    """Resolve ``make_simulate``'s ``checkpoint`` argument to an explicit :class:`Checkpointing`.

    Raises:
      ValueError: for an unknown ``checkpoint``, a segment or ``truncate``
        that does not divide ``n_steps`` (naming both and the nearest
        divisors), or lengths that do not nest with ``save_every``.
    """
    n = int(n_steps)
    if n < 1:
        raise ValueError(f"n_steps={n_steps!r}: must be >= 1")
    save_every = n if save_every is None else int(save_every)
    if save_every < 1 or n % save_every:
        raise ValueError(f"save_every={save_every!r}: must be >= 1 and divide n_steps={n}")
    if truncate is not None:
        if isinstance(truncate, bool) or int(truncate) != truncate or truncate < 1:
            raise ValueError(f"truncate={truncate!r}: must be None or an integer number of steps >= 1")
        truncate = int(truncate)
        if n % truncate:
            raise ValueError(f"truncate={truncate}: the truncation window must divide n_steps={n} "
                             f"(nearest: {_nearest_divisors(truncate, n)})")
    if checkpoint is None or checkpoint is False:
        plan = Checkpointing(())
    elif checkpoint is True:
        plan = Checkpointing((save_every,))
    elif isinstance(checkpoint, Checkpointing):
        plan = checkpoint
    elif isinstance(checkpoint, str):
        if checkpoint == "nested":
            plan = Checkpointing.nested(n, save_every, truncate)
        elif checkpoint == "binomial":
            plan = Checkpointing.binomial(n, save_every, truncate)
        else:
            raise ValueError(f"checkpoint={checkpoint!r}: allowed strings are 'nested' and 'binomial' (or None, "
                             "True, an int segment length, a tuple of them, a Checkpointing)")
    elif isinstance(checkpoint, (int, np.integer)):
        if checkpoint < 1:
            raise ValueError(f"checkpoint={checkpoint!r}: a segment length must be >= 1 step")
        plan = Checkpointing((int(checkpoint),))
    elif isinstance(checkpoint, (tuple, list)):
        plan = Checkpointing(tuple(checkpoint))
    else:
        raise ValueError(f"checkpoint={checkpoint!r}: expected None, a bool, an int segment length, a tuple of "
                         "them, 'nested', 'binomial' or a Checkpointing")
    for s in plan.segments:
        if n % s:
            raise ValueError(f"checkpoint segment {s} does not divide n_steps={n}: there is no remainder segment; "
                             f"choose a length that divides n_steps (nearest: {_nearest_divisors(s, n)})")
    if not _nests(set(plan.segments) | _fixed_sizes(n, save_every, truncate)):
        raise ValueError(_nest_error(n, save_every, truncate, plan.segments))
    return plan


def _block_sizes(n, save_every, segments, truncate) -> list[int]:
    """The nest of block lengths of :func:`make_simulate`, from one step to ``n``."""
    return sorted({1} | set(segments) | _fixed_sizes(n, save_every, truncate))


__all__ += ["Checkpointing", "checkpoint_plan", "STEP_RESIDUALS", "DEFAULT_LAMBDA", "MIN_POINTS_ACROSS"]  # used as jvortex.solver.X
