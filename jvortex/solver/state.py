r"""The evolving state of a simulation, its exact clock, and the checks of a starting state.

:class:`State` is a pytree: the grid vorticity, the time and step count, the bodies' poses
(:class:`~jvortex.bodies.pose.Pose`), the last step's forces and torques, the collision stiffness,
the box-mean drift, the impulse removed by outflow damping, the :class:`Clock` and the
:class:`~jvortex.solver.errors.Failure` record.

**Exact clock.** The time after step :math:`n` is :math:`t_0 + n\Delta t`, computed from the integer
step count since the clock's origin (:class:`Clock`), never a running float sum: after 100,000
float32 steps of :math:`10^{-3}` a running sum is off by about 0.04, this clock by one rounding of
:math:`t` (:func:`advance_clock`). If :math:`\Delta t` changes between calls, or ``State.t`` is set by
hand, the clock takes the current time as its new origin.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jvortex.bodies.fields import grid_period
from jvortex.bodies.levelset import heaviside
from jvortex.bodies.motions import is_free, poses
from jvortex.bodies.pose import Pose, displacement
from jvortex.core.pytrees import pytree_dataclass
from jvortex.solver import errors
from jvortex.solver.config import Config, operators

__all__ = ["State", "Clock", "init_state", "check_bodies", "advance_clock", "MIN_POINTS_ACROSS", "EDGE_LAYERS"]



@pytree_dataclass
@dataclasses.dataclass(frozen=True)
class Clock:
    r"""The clock's origin :math:`t_0`, the steps :math:`n` taken since it (int32) and the :math:`\Delta t`
    they were taken with: the time is :math:`t_0 + n\Delta t`."""

    t0: Any
    n: Any
    dt: Any


def advance_clock(clock: Clock, t, dt):
    r"""``(clock, t_new)`` after one more step of ``dt`` from time ``t``: :math:`t_0 + (n + 1)\Delta t`.

    The origin moves to ``t`` (and :math:`n` restarts) when ``dt`` differs from the clock's, or when
    ``t`` is not :math:`t_0 + n\Delta t` (to a few roundings: the state's time was set by hand).
    """
    dt = jnp.asarray(dt, clock.t0.dtype)
    expected = clock.t0 + clock.n.astype(dt.dtype) * clock.dt
    tol = 8 * jnp.finfo(dt.dtype).eps * jnp.maximum(jnp.abs(expected), jnp.abs(t))
    keep = (clock.dt == dt) & (jnp.abs(expected - t) <= tol)
    t0 = jnp.where(keep, clock.t0, t)
    n = jnp.where(keep, clock.n, 0) + 1
    return Clock(t0, n, dt), t0 + n.astype(dt.dtype) * dt


@pytree_dataclass
@dataclasses.dataclass(frozen=True)
class State:
    """The evolving state.

    Attributes:
      omega: grid vorticity (2-D: ``grid.shape``; 3-D: ``(3, *grid.shape)``).
      t, step: time and step count (int32); ``t`` is :math:`t_0 + n\\Delta t` of the :class:`Clock`.
      forces, torques: each body's hydrodynamic force ``(n_bodies, d)`` and
        torque (2-D: ``(n_bodies,)``; 3-D ``(n_bodies, 3)``) from the last step's penalization, at the
        time ``t - dt`` (:mod:`jvortex.bodies.penalization`).
      impulse_sink: the impulse removed by outflow damping so far, ``(d,)``.
      poses: every body's :class:`~jvortex.bodies.pose.Pose` at ``t`` (stacked); it drives the free bodies.
      kappa: the collision stiffness of each pair ``(n_bodies, n_bodies)``,
        frozen while the pair is in range (:mod:`jvortex.bodies.collisions`).
      drift: the change of the box-mean velocity (``mean_flow="momentum"``), ``(d,)``.
      clock: the :class:`Clock` behind ``t``.
      failure: the first failure of the run (:class:`~jvortex.solver.errors.Failure`).
    """

    omega: Any
    t: Any
    step: Any
    forces: Any
    torques: Any
    impulse_sink: Any
    poses: Any
    kappa: Any
    drift: Any
    clock: Any
    failure: Any

    @property
    def overflow(self):
        """Whether a stencil remesh overflowed ``max_shift`` (the failure record's code)."""
        return self.failure.code == errors.OVERFLOW

    @property
    def failed(self):
        """Whether anything failed (a stencil overflow or non-finite values)."""
        return self.failure.code != errors.OK

    @property
    def kinematics(self) -> Pose:
        """The bodies' poses (the name earlier versions used; see :attr:`poses`)."""
        return self.poses


def _is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


#: the fewest grid points across a body (twice its largest inscribed radius over h) that resolve it
MIN_POINTS_ACROSS = 8
#: node layers at the edge of an unbounded box that a body's mask must not reach
EDGE_LAYERS = 4


def check_bodies(config: Config, bodies, t: float = 0.0, state_poses=None):
    """Check concrete bodies against the grid at time ``t`` (free bodies at the poses ``state_poses``).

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
    dtype = jnp.asarray(x).dtype
    if state_poses is None:
        state_poses = _poses(bodies, t, dtype, grid.ndim)
    phis = [np.asarray(p) for p in _level_sets(config, tuple(bodies), state_poses, t, dtype)]
    for i, b in enumerate(bodies):
        phi = phis[i]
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
            r = np.asarray(displacement(jnp.asarray(x), state_poses.position[i], grid_period(grid)))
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
        across = 2 * float(phis[i].max()) / grid.h
        if across < MIN_POINTS_ACROSS * (1 - 1e-9):  # round-off must not refuse exactly 8
            raise ValueError(f"bodies[{i}]: only {across:.3g} grid points across the body (twice its inscribed "
                             f"radius over h = {grid.h:.3g}); at least {MIN_POINTS_ACROSS} are needed to resolve it")


# The array work of a starting state runs as one compiled program per configuration (and body
# structure), not op by op: eagerly, each distinct operation is compiled on its own (a starting
# state with one body took ~70 small compilations, 3-4 s on a 2-core machine).


@functools.partial(jax.jit, static_argnums=(0, 4))
def _level_sets(config, bodies, state_poses, t, dtype):
    f = operators(config).body_fields(bodies, state_poses, t, dtype)
    return [] if f is None else list(f.phi)


@functools.partial(jax.jit, static_argnums=(2, 3))
def _poses(bodies, t, dtype, ndim):
    return poses(bodies, t, dtype, ndim=ndim)


@functools.partial(jax.jit, static_argnums=(0,))
def _initial_state(config, omega, t, bodies):
    n, nd = len(bodies), config.ndim
    dt = omega.dtype
    p = poses(bodies, t, dt, ndim=nd)
    tt = jnp.asarray(t, dt)
    return State(omega, tt, jnp.asarray(0, jnp.int32), jnp.zeros((n, nd), dt),
                 jnp.zeros((n,) if nd == 2 else (n, 3), dt), jnp.zeros(nd if nd == 2 else 3, dt), p,
                 jnp.zeros((n, n), dt), jnp.zeros(nd, dt), Clock(tt, jnp.asarray(0, jnp.int32), jnp.zeros((), dt)),
                 errors.Failure.none(dt))


def init_state(config: Config, omega, t: float = 0.0, bodies=()) -> State:
    """Initial :class:`State` from a grid vorticity field.

    ``bodies`` (those of the :class:`~jvortex.solver.config.Params` the state will be stepped with)
    size the force arrays and are checked against the grid (:func:`check_bodies`) when they are
    concrete; under ``jit``/``grad``/``vmap`` (traced shapes) the size check runs with the run
    (:func:`jvortex.solver.step.make_step` raises through :mod:`jvortex.solver.errors`).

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
    return _initial_state(config, omega, jnp.asarray(t, omega.dtype), bodies)
