r"""Rigid bodies with prescribed motion, and their level sets.

A :class:`Body` is a shape (:mod:`jvortex.bodies.shapes`, defined in the body frame)
and a motion: a pure function of time that gives the body's pose, position
:math:`X(t)` and angle :math:`\theta(t)`. Velocities and accelerations are
the exact time derivatives of the pose (``jax.jvp``), so a new motion only
has to define ``pose``.

The level set moves exactly with the rigid motion and is never advected
numerically (Coquerelle & Cottet 2008, J. Comput. Phys. 227, 9121-9137):

.. math::  \phi(x, t) = \phi_0\big(R(\theta(t))^T (x - X(t))\big),

and the rigid velocity field of the body is
:math:`\bar u(x, t) = V(t) + \Omega(t)\,\hat z\times(x - X(t))` in 2-D.
Convention: :math:`\phi > 0` inside the solid.

Motions (all pytrees; every field is a differentiable leaf):

* :class:`Fixed` — at rest;
* :class:`ConstantVelocity` — :math:`X = X_0 + V t`;
* :class:`ImpulsiveStart` — at rest until ``t_start``, then :math:`X = X_0 + V (t - t_\mathrm{start})`;
* :class:`Oscillating` — :math:`X = X_0 + A \sin(2\pi f t + \varphi)` (in-line or transverse by the direction of ``A``);
* :class:`Rotating` — about a fixed centre, :math:`\theta = \theta_0 + \Omega t`;
* :class:`Sliding` — a surface moving along itself at velocity :math:`V` while
  the level set stays put: the moving wall of a Couette flow or a conveyor belt
  (only meaningful for shapes invariant along :math:`V`, such as a wall that
  spans a periodic axis);
* :class:`Free` — a free rigid body of density :math:`\rho_s`: its motion comes
  from the flow (two-way coupling, :mod:`jvortex.bodies.coupling`). Its fields are the
  initial conditions; the evolving pose and velocity live in
  ``State.kinematics`` (:class:`Kinematics`), and during a step the body moves
  at constant velocity from the pose of the step's start (:func:`at`).

Rotation is 2-D only for now; in 3-D the angle is ignored (bodies translate). Poses, level sets
and rigid velocities come from :class:`~jvortex.bodies.pose.Pose` in both dimensions.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp

from jvortex.bodies.pose import Pose, displacement
from jvortex.core.pytrees import pytree_dataclass

__all__ = [
    "Body",
    "Fixed",
    "ConstantVelocity",
    "ImpulsiveStart",
    "Oscillating",
    "Rotating",
    "Sliding",
    "Free",
    "Pose",
    "Kinematics",
    "is_free",
    "body_pose",
    "poses",
    "current_pose",
    "body_acceleration",
    "at",
    "pose",
    "velocity",
    "acceleration",
    "level_set",
    "rigid_velocity",
    "displacement",
]

#: The name earlier versions gave the stacked poses of a state (now :class:`~jvortex.bodies.pose.Pose`).
Kinematics = Pose



def _vec(x):
    return jnp.asarray(x, dtype=jnp.result_type(float))


def _scalar(x):
    return jnp.asarray(x, dtype=jnp.result_type(float))


@pytree_dataclass
@dataclasses.dataclass(frozen=True)
class Fixed:
    """A body at rest at ``position`` with orientation ``angle``."""

    position: Any
    angle: Any = 0.0

    def pose(self, t):
        # independent of t, so that jit hoists a fixed body's level set out of a time loop
        return _vec(self.position), _scalar(self.angle)


@pytree_dataclass
@dataclasses.dataclass(frozen=True)
class ConstantVelocity:
    r"""Translation at constant velocity, :math:`X(t) = X_0 + V t`."""

    position: Any
    velocity: Any
    angle: Any = 0.0

    def pose(self, t):
        return _vec(self.position) + _vec(self.velocity) * t, _scalar(self.angle) + 0 * t


@pytree_dataclass
@dataclasses.dataclass(frozen=True)
class ImpulsiveStart:
    r"""At rest until ``t_start``, then constant velocity:
    :math:`X(t) = X_0 + V\max(t - t_\mathrm{start}, 0)`; the velocity at
    ``t = t_start`` itself is ``V`` (the motion has started)."""

    position: Any
    velocity: Any
    t_start: Any = 0.0
    angle: Any = 0.0

    def pose(self, t):
        tau = jnp.where(t >= self.t_start, t - self.t_start, 0.0 * t)
        return _vec(self.position) + _vec(self.velocity) * tau, _scalar(self.angle) + 0 * t


@pytree_dataclass
@dataclasses.dataclass(frozen=True)
class Oscillating:
    r"""Harmonic translation :math:`X(t) = X_0 + A\sin(2\pi f t + \varphi)`.

    ``amplitude`` is a vector: along the free stream for in-line, across it
    for transverse oscillation.
    """

    position: Any
    amplitude: Any
    frequency: Any
    phase: Any = 0.0
    angle: Any = 0.0

    def pose(self, t):
        s = jnp.sin(2 * jnp.pi * self.frequency * t + self.phase)
        return _vec(self.position) + _vec(self.amplitude) * s, _scalar(self.angle) + 0 * t


@pytree_dataclass
@dataclasses.dataclass(frozen=True)
class Rotating:
    r"""Rotation about a fixed centre, :math:`\theta(t) = \theta_0 + \Omega t` (2-D)."""

    position: Any
    angular_velocity: Any
    angle: Any = 0.0

    def pose(self, t):
        return _vec(self.position) + 0 * t, _scalar(self.angle) + self.angular_velocity * t


@pytree_dataclass
@dataclasses.dataclass(frozen=True)
class Sliding:
    r"""A surface sliding along itself: fixed level set, rigid velocity :math:`V`.

    The pose does not change, but :func:`velocity` returns ``velocity``: the
    penalization drives the flow inside the body to :math:`V`. Use it for
    walls that span a periodic axis (a Couette flow's moving walls), where a
    translation along the wall leaves the wall in place.
    """

    position: Any
    velocity: Any
    angle: Any = 0.0

    def pose(self, t):
        return _vec(self.position), _scalar(self.angle)

    def rates(self, t):
        return _vec(self.velocity), 0.0 * _scalar(self.angle)


@pytree_dataclass
@dataclasses.dataclass(frozen=True)
class Free:
    r"""A free rigid body of density ``density`` (the ratio :math:`\rho_s/\rho_f`, > 0).

    The fields are the initial pose and velocity at time ``t0``; within a step
    the body moves at constant velocity, :math:`X(t) = X_0 + V(t - t_0)`,
    :math:`\theta(t) = \theta_0 + \Omega(t - t_0)`. The solver replaces them at
    every step with the state's :class:`Kinematics` (:func:`at`). The shape's
    centroid must be its origin (the body rotates about it).
    """

    position: Any
    velocity: Any = None
    angle: Any = 0.0
    angular_velocity: Any = 0.0
    density: Any = 1.0
    t0: Any = 0.0

    def pose(self, t):
        tau = t - self.t0
        v = 0 * _vec(self.position) if self.velocity is None else _vec(self.velocity)
        return _vec(self.position) + v * tau, _scalar(self.angle) + self.angular_velocity * tau


def is_free(body) -> bool:
    """Whether ``body`` is a free body (its motion is :class:`Free`)."""
    return isinstance(body.motion, Free)


@pytree_dataclass
@dataclasses.dataclass(frozen=True)
class Body:
    """A rigid body: a shape in its own frame and a prescribed motion."""

    shape: Any
    motion: Any


def pose(body: Body, t):
    """``(X, theta)``: position ``(d,)`` and angle at time ``t``."""
    return body.motion.pose(jnp.asarray(t, jnp.result_type(float)))


def velocity(body: Body, t):
    r"""``(V, Omega)``: :math:`dX/dt` and :math:`d\theta/dt` at ``t`` (exact, by ``jax.jvp``).

    A motion with a ``rates(t)`` method (:class:`Sliding`) gives its velocity directly.
    """
    t = jnp.asarray(t, jnp.result_type(float))
    if hasattr(body.motion, "rates"):
        return body.motion.rates(t)
    _, (v, w) = jax.jvp(body.motion.pose, (t,), (jnp.ones_like(t),))
    return v, w


def acceleration(body: Body, t):
    r"""``(dV/dt, dOmega/dt)`` at ``t`` (exact, by nested ``jax.jvp``)."""
    t = jnp.asarray(t, jnp.result_type(float))
    _, (a, alpha) = jax.jvp(lambda s: velocity(body, s), (t,), (jnp.ones_like(t),))
    return a, alpha


def body_pose(body: Body, t, ndim: int | None = None) -> Pose:
    r"""The :class:`~jvortex.bodies.pose.Pose` of a prescribed body at time ``t``: its motion's position and
    orientation, and their exact time derivatives (:func:`velocity`).

    In 3-D the motions translate only (their ``angle`` is ignored: the orientation is the identity
    quaternion and the angular velocity zero); rotating motions in 3-D come with the 3-D bodies.
    """
    X, theta = pose(body, t)
    V, W = velocity(body, t)
    X, V = jnp.asarray(X), jnp.asarray(V)
    d = X.shape[-1] if ndim is None else ndim
    if d == 2:
        return Pose(X, jnp.asarray(theta, X.dtype), V.astype(X.dtype), jnp.asarray(W, X.dtype))
    return dataclasses.replace(Pose.at_rest(X, 3), velocity=V.astype(X.dtype))


def poses(bodies, t, dtype=None, ndim: int | None = None) -> Pose:
    """The stacked :class:`~jvortex.bodies.pose.Pose` of ``bodies`` at time ``t`` (leading axis: body).

    Free bodies give their initial conditions (the fields of :class:`Free`, at its ``t0``); the solver
    carries their poses in ``State.poses`` from then on.
    """
    dtype = dtype or jnp.result_type(float)
    if not bodies:
        return Pose.empty(2 if ndim is None else ndim, dtype)
    out = []
    for b in bodies:
        if is_free(b):
            m = b.motion
            x = jnp.asarray(m.position, dtype)
            v = 0 * x if m.velocity is None else jnp.asarray(m.velocity, dtype)
            if x.shape[-1] == 2:
                p = Pose(x, jnp.asarray(m.angle, dtype), v, jnp.asarray(m.angular_velocity, dtype))
            else:
                p = dataclasses.replace(Pose.at_rest(x, 3), velocity=v)
        else:
            p = body_pose(b, t, ndim)
        out.append(jax.tree_util.tree_map(lambda a: jnp.asarray(a, dtype), p))
    return jax.tree_util.tree_map(lambda *a: jnp.stack(a), *out)


def current_pose(body: Body, state_poses: Pose, i: int, t) -> Pose:
    """Body ``i``'s pose at time ``t``: a free body's from the state (``state_poses[i]``), a prescribed
    body's from its motion (:func:`body_pose`)."""
    if is_free(body):
        return state_poses[i]
    return body_pose(body, t, jnp.shape(state_poses.position)[-1] if jnp.size(state_poses.position) else None)


def at(body: Body, state_poses: Pose, i: int, t) -> Body:
    """Body ``i`` of a state as a :class:`Body`: a 2-D free body moved to the pose ``state_poses[i]`` at time ``t``
    (its :class:`Free` motion then continues at constant velocity); others unchanged."""
    if not is_free(body):
        return body
    p = state_poses[i]
    if p.ndim != 2:
        raise ValueError("at: a 3-D free body's orientation is a quaternion; use current_pose instead")
    m = dataclasses.replace(body.motion, position=p.position, angle=p.orientation, velocity=p.velocity,
                            angular_velocity=p.angular_velocity, t0=t)
    return Body(body.shape, m)


def body_acceleration(body: Body, t, ndim: int):
    r"""``(dV/dt, dOmega/dt)`` of a body at ``t``: exact for prescribed motions (:func:`acceleration`),
    zero for a free body (it moves at constant velocity within a step)."""
    if is_free(body):
        return jnp.zeros(ndim), (jnp.zeros(()) if ndim == 2 else jnp.zeros(3))
    a, alpha = acceleration(body, t)
    if ndim == 3:
        alpha = jnp.zeros(3)
    return a, alpha


def level_set(body: Body, x, t, period=None):
    r""":math:`\phi(x, t) = \phi_0(R^T(x - X))` at points ``x`` of shape ``(..., d)`` (:meth:`Pose.level_set`).

    ``period``: per axis, the box length of a periodic axis or ``None``
    (:func:`~jvortex.bodies.pose.displacement`).
    """
    return body_pose(body, t, x.shape[-1]).level_set(body.shape, x, period)


def rigid_velocity(body: Body, x, t, period=None):
    r"""The body's velocity field :math:`V + \Omega\times(x - X)`, shape ``(d, ...)`` for ``x`` of shape ``(..., d)``."""
    return body_pose(body, t, x.shape[-1]).rigid_velocity(x, period)
