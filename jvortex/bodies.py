r"""Rigid bodies with prescribed motion, and their level sets.

A :class:`Body` is a shape (:mod:`jvortex.shapes`, defined in the body frame)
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
* :class:`Rotating` — about a fixed centre, :math:`\theta = \theta_0 + \Omega t`.

Rotation is 2-D only for now; in 3-D the angle is ignored (bodies translate).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp

__all__ = [
    "Body",
    "Fixed",
    "ConstantVelocity",
    "ImpulsiveStart",
    "Oscillating",
    "Rotating",
    "pose",
    "velocity",
    "acceleration",
    "level_set",
    "rigid_velocity",
]


def _pytree(cls):
    fields = [f.name for f in dataclasses.fields(cls)]
    return jax.tree_util.register_dataclass(cls, data_fields=fields, meta_fields=[])


def _vec(x):
    return jnp.asarray(x, dtype=jnp.result_type(float))


def _scalar(x):
    return jnp.asarray(x, dtype=jnp.result_type(float))


@_pytree
@dataclasses.dataclass(frozen=True)
class Fixed:
    """A body at rest at ``position`` with orientation ``angle``."""

    position: Any
    angle: Any = 0.0

    def pose(self, t):
        # independent of t, so that jit hoists a fixed body's level set out of a time loop
        return _vec(self.position), _scalar(self.angle)


@_pytree
@dataclasses.dataclass(frozen=True)
class ConstantVelocity:
    r"""Translation at constant velocity, :math:`X(t) = X_0 + V t`."""

    position: Any
    velocity: Any
    angle: Any = 0.0

    def pose(self, t):
        return _vec(self.position) + _vec(self.velocity) * t, _scalar(self.angle) + 0 * t


@_pytree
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


@_pytree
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


@_pytree
@dataclasses.dataclass(frozen=True)
class Rotating:
    r"""Rotation about a fixed centre, :math:`\theta(t) = \theta_0 + \Omega t` (2-D)."""

    position: Any
    angular_velocity: Any
    angle: Any = 0.0

    def pose(self, t):
        return _vec(self.position) + 0 * t, _scalar(self.angle) + self.angular_velocity * t


@_pytree
@dataclasses.dataclass(frozen=True)
class Body:
    """A rigid body: a shape in its own frame and a prescribed motion."""

    shape: Any
    motion: Any


def pose(body: Body, t):
    """``(X, theta)``: position ``(d,)`` and angle at time ``t``."""
    return body.motion.pose(jnp.asarray(t, jnp.result_type(float)))


def velocity(body: Body, t):
    r"""``(V, Omega)``: :math:`dX/dt` and :math:`d\theta/dt` at ``t`` (exact, by ``jax.jvp``)."""
    t = jnp.asarray(t, jnp.result_type(float))
    _, (v, w) = jax.jvp(body.motion.pose, (t,), (jnp.ones_like(t),))
    return v, w


def acceleration(body: Body, t):
    r"""``(dV/dt, dOmega/dt)`` at ``t`` (exact, by nested ``jax.jvp``)."""
    t = jnp.asarray(t, jnp.result_type(float))
    _, (a, alpha) = jax.jvp(lambda s: velocity(body, s), (t,), (jnp.ones_like(t),))
    return a, alpha


def _rotation(theta, d):
    if d != 2:
        return jnp.eye(d, dtype=jnp.result_type(theta))
    c, s = jnp.cos(theta), jnp.sin(theta)
    return jnp.stack([jnp.stack([c, -s]), jnp.stack([s, c])])


def level_set(body: Body, x, t):
    r""":math:`\phi(x, t) = \phi_0(R^T(x - X))` at points ``x`` of shape ``(..., d)``."""
    X, theta = pose(body, t)
    d = x.shape[-1]
    R = _rotation(theta, d).astype(x.dtype)
    y = (x - X.astype(x.dtype)) @ R  # rows: R^T (x - X)
    return body.shape(y)


def rigid_velocity(body: Body, x, t):
    r"""The body's velocity field :math:`V + \Omega\hat z\times(x - X)`, shape ``(d, ...)`` for ``x`` of shape ``(..., d)``."""
    X, _ = pose(body, t)
    V, w = velocity(body, t)
    d = x.shape[-1]
    V = V.astype(x.dtype)
    if d == 2:
        r = x - X.astype(x.dtype)
        w = jnp.asarray(w, x.dtype)
        return jnp.stack([V[0] - w * r[..., 1], V[1] + w * r[..., 0]])
    return jnp.broadcast_to(V.reshape((d,) + (1,) * (x.ndim - 1)), (d,) + x.shape[:-1])
