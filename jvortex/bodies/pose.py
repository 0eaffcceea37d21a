r"""The pose of a rigid body, one type for 2-D and 3-D.

A :class:`Pose` is where a body is and how it moves at one instant:

* ``position`` :math:`X`, shape ``(..., d)``;
* ``orientation``: in 2-D the angle :math:`\theta` (``(...)``), in 3-D a unit quaternion
  :math:`q = (w, x, y, z)` (``(..., 4)``), the rotation from the body frame to the world frame;
* ``velocity`` :math:`V`, ``(..., d)``;
* ``angular_velocity`` :math:`\Omega`: in 2-D a scalar (about :math:`\hat z`), in 3-D a vector ``(..., 3)``,
  both in the world frame.

Leading axes are the bodies of a simulation (``State.poses`` holds one pose per body, stacked);
``pose[i]`` is body ``i``'s. From a pose come the two fields a body puts on the grid, in either
dimension (Coquerelle & Cottet 2008, J. Comput. Phys. 227, 9121-9137):

.. math::  \phi(x) = \phi_0\big(R^T(x - X)\big), \qquad \bar u(x) = V + \Omega\times(x - X),

the level set of the shape :math:`\phi_0` (defined in the body frame, :mod:`jvortex.bodies.shapes`)
at the pose, never advected, and the rigid velocity (2-D: :math:`\Omega\times r = \Omega(-r_y, r_x)`).
With :math:`q = (w, \mathbf v)` the rotation matrix is
:math:`R = (w^2 - |\mathbf v|^2)I + 2\mathbf v\mathbf v^T + 2w[\mathbf v]_\times`
(Shoemake 1985), and orientations advance exactly for a constant angular velocity over a step:
:math:`q \leftarrow \exp(\tfrac12\Omega\Delta t)\otimes q` (:func:`advance_orientation`), which keeps
:math:`|q| = 1` to round-off.

Precision: the products :math:`R^T(x - X)` and :math:`\Omega\times r` are written as explicit
sums over the :math:`d \le 3` components, so no matrix unit runs them at reduced precision
(TF32 on recent GPUs); where a product goes through :func:`jax.numpy.einsum` it asks for
``precision=HIGHEST``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp

from jvortex.core.pytrees import pytree_dataclass

__all__ = [
    "Pose",
    "rotation_matrix",
    "quaternion_to_matrix",
    "quaternion_multiply",
    "quaternion_from_axis_angle",
    "advance_orientation",
    "displacement",
    "HIGHEST",
]

#: The matmul precision of every level-set, projection and stretching product (full float32 on GPUs).
HIGHEST = jax.lax.Precision.HIGHEST


def displacement(x, X, period=None):
    r""":math:`x - X` at points ``x`` ``(..., d)``; along axes with a ``period`` :math:`L`, the nearest image
    :math:`r - L\,\mathrm{round}(r/L)` (so a body crossing a periodic edge reappears on the other side)."""
    r = x - jnp.asarray(X).astype(x.dtype)
    if period is None:
        return r
    cols = [r[..., k] if p is None else r[..., k] - p * jnp.round(r[..., k] / p) for k, p in enumerate(period)]
    return jnp.stack(cols, axis=-1)


def quaternion_multiply(p, q):
    r"""The Hamilton product :math:`p\otimes q` of quaternions ``(..., 4)`` stored as :math:`(w, x, y, z)`."""
    pw, px, py, pz = (p[..., k] for k in range(4))
    qw, qx, qy, qz = (q[..., k] for k in range(4))
    return jnp.stack([pw * qw - px * qx - py * qy - pz * qz,
                      pw * qx + px * qw + py * qz - pz * qy,
                      pw * qy - px * qz + py * qw + pz * qx,
                      pw * qz + px * qy - py * qx + pz * qw], axis=-1)


def quaternion_to_matrix(q):
    r"""The rotation matrix ``(..., 3, 3)`` of a quaternion ``(..., 4)`` (normalised first):
    :math:`R = (w^2 - |\mathbf v|^2)I + 2\mathbf v\mathbf v^T + 2w[\mathbf v]_\times`."""
    q = q / jnp.sqrt(jnp.sum(q * q, axis=-1, keepdims=True))
    w, x, y, z = (q[..., k] for k in range(4))
    rows = [[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]]
    return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


def _safe_norm(v):
    """``|v|`` along the last axis with a finite gradient at ``v = 0`` (double ``where``)."""
    n2 = jnp.sum(v * v, axis=-1)
    pos = n2 > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, n2, 1.0)), 0.0)


def quaternion_from_axis_angle(axis, angle=None):
    r"""The unit quaternion :math:`(\cos\frac\alpha2, \sin\frac\alpha2\,\hat n)` of a rotation by
    :math:`\alpha` about :math:`\hat n`.

    With ``angle=None`` the rotation vector :math:`\alpha\hat n` = ``axis`` is given whole (its norm
    is the angle); the map is smooth through :math:`\alpha = 0` (gradient included).
    """
    axis = jnp.asarray(axis)
    if angle is None:
        alpha = _safe_norm(axis)
        half = 0.5 * alpha
        small = alpha < 1e-4
        # sin(a/2)/a = 1/2 - a^2/48 + ...: the series near zero keeps the derivative finite there
        a_safe = jnp.where(small, 1.0, alpha)
        k = jnp.where(small, 0.5 - alpha**2 / 48, jnp.sin(half) / a_safe)
        return jnp.concatenate([jnp.cos(half)[..., None], k[..., None] * axis], axis=-1)
    angle = jnp.asarray(angle, axis.dtype)
    n = axis / _safe_norm(axis)[..., None]
    return jnp.concatenate([jnp.cos(angle / 2)[..., None], jnp.sin(angle / 2)[..., None] * n], axis=-1)


def rotation_matrix(orientation, ndim: int):
    """The rotation matrix ``(..., d, d)`` of an orientation: an angle in 2-D, a quaternion in 3-D."""
    if ndim == 2:
        c, s = jnp.cos(orientation), jnp.sin(orientation)
        return jnp.stack([jnp.stack([c, -s], axis=-1), jnp.stack([s, c], axis=-1)], axis=-2)
    if ndim == 3:
        return quaternion_to_matrix(orientation)
    raise ValueError(f"ndim={ndim!r}: poses are 2-D or 3-D")


def advance_orientation(orientation, angular_velocity, dt, ndim: int):
    r"""The orientation after turning at the constant (world-frame) angular velocity :math:`\Omega` for
    :math:`\Delta t`: :math:`\theta + \Omega\Delta t` in 2-D, :math:`\exp(\tfrac12\Omega\Delta t)\otimes q`
    in 3-D (exact for constant :math:`\Omega`; renormalised, so :math:`|q| = 1` to round-off)."""
    if ndim == 2:
        return orientation + dt * angular_velocity
    dq = quaternion_from_axis_angle(dt * angular_velocity)
    q = quaternion_multiply(dq, orientation)
    return q / jnp.sqrt(jnp.sum(q * q, axis=-1, keepdims=True))



@pytree_dataclass
@dataclasses.dataclass(frozen=True)
class Pose:
    r"""Position, orientation, velocity and angular velocity of one body or of a stack of bodies.

    2-D: ``position`` and ``velocity`` ``(..., 2)``, ``orientation`` (the angle) and
    ``angular_velocity`` ``(...)``. 3-D: ``position`` and ``velocity`` ``(..., 3)``, ``orientation`` a
    unit quaternion ``(..., 4)`` as :math:`(w, x, y, z)`, ``angular_velocity`` ``(..., 3)``. The
    dimension is read from ``position``. ``pose[i]`` indexes the leading (body) axis.
    """

    position: Any
    orientation: Any
    velocity: Any
    angular_velocity: Any

    @property
    def ndim(self) -> int:
        """The space dimension (the length of ``position``'s last axis)."""
        return jnp.shape(self.position)[-1]

    @property
    def angle(self):
        """2-D: the orientation angle (the name earlier versions used)."""
        if self.ndim != 2:
            raise AttributeError("Pose.angle: 3-D orientations are quaternions; use Pose.orientation")
        return self.orientation

    def __getitem__(self, i) -> "Pose":
        return jax.tree_util.tree_map(lambda a: a[i], self)

    @classmethod
    def at_rest(cls, position, ndim: int | None = None, dtype=None) -> "Pose":
        """A body at ``position`` in its reference orientation, at rest (leading axes allowed)."""
        position = jnp.asarray(position, dtype)
        d = position.shape[-1] if ndim is None else ndim
        lead = position.shape[:-1]
        dt = position.dtype
        if d == 2:
            return cls(position, jnp.zeros(lead, dt), jnp.zeros_like(position), jnp.zeros(lead, dt))
        q = jnp.zeros(lead + (4,), dt).at[..., 0].set(1)
        return cls(position, q, jnp.zeros_like(position), jnp.zeros(lead + (3,), dt))

    @classmethod
    def empty(cls, ndim: int, dtype) -> "Pose":
        """No bodies: every leaf with a leading axis of length 0."""
        o, w = ((), ()) if ndim == 2 else ((4,), (3,))
        return cls(jnp.zeros((0, ndim), dtype), jnp.zeros((0,) + o, dtype), jnp.zeros((0, ndim), dtype),
                   jnp.zeros((0,) + w, dtype))

    def rotation(self):
        """The rotation matrix ``(..., d, d)`` from the body frame to the world frame."""
        return rotation_matrix(self.orientation, self.ndim)

    def to_body_frame(self, x, period=None):
        r""":math:`R^T(x - X)` at points ``x`` ``(..., d)`` of one body's pose (nearest periodic image
        along axes with a ``period``). Explicit component sums: full precision on any device."""
        d = self.ndim
        r = displacement(x, self.position, period)
        R = self.rotation().astype(x.dtype)
        return jnp.stack([sum(r[..., j] * R[j, k] for j in range(d)) for k in range(d)], axis=-1)

    def level_set(self, shape, x, period=None):
        r"""The level set :math:`\phi_0(R^T(x - X))` of ``shape`` (body frame) at this pose, points ``x`` ``(..., d)``."""
        return shape(self.to_body_frame(x, period))

    def rigid_velocity(self, x, period=None):
        r"""The rigid velocity :math:`V + \Omega\times(x - X)` at points ``x`` ``(..., d)``, shape ``(d, ...)``."""
        return self.rigid_velocity_at(displacement(x, self.position, period))

    def rigid_velocity_at(self, r):
        r""":math:`V + \Omega\times r` for displacements ``r = x - X`` ``(..., d)``, shape ``(d, ...)``."""
        d = self.ndim
        V = jnp.asarray(self.velocity).astype(r.dtype)
        W = jnp.asarray(self.angular_velocity).astype(r.dtype)
        if d == 2:
            return jnp.stack([V[0] - W * r[..., 1], V[1] + W * r[..., 0]])
        cross = [W[1] * r[..., 2] - W[2] * r[..., 1], W[2] * r[..., 0] - W[0] * r[..., 2],
                 W[0] * r[..., 1] - W[1] * r[..., 0]]
        return jnp.stack([V[k] + cross[k] for k in range(3)])

    def advance(self, dt) -> "Pose":
        r"""The pose after moving rigidly at constant :math:`V` and :math:`\Omega` for ``dt``:
        :math:`X + V\Delta t` and :func:`advance_orientation`."""
        return dataclasses.replace(self, position=self.position + dt * self.velocity,
                                   orientation=advance_orientation(self.orientation, self.angular_velocity, dt,
                                                                   self.ndim))
