r"""The body fields of one step: computed once at the step's poses, shared by every stage.

At the start of a step each body :math:`i` is at its :class:`~jvortex.bodies.pose.Pose`
(prescribed bodies: their motion at :math:`t^n`; free bodies: ``State.poses``). On the grid it
puts

* its level set :math:`\phi_i = \phi_{0,i}(R_i^T(x - X_i))` (never advected);
* its mask :math:`\chi_i = H_\varepsilon(\phi_i - s\varepsilon)` (``Config.smoothing`` :math:`= \varepsilon/h`,
  ``Config.mask_shift`` :math:`= s`; :func:`jvortex.bodies.levelset.heaviside`);
* its rigid velocity :math:`\bar u_i = V_i + \Omega_i\times(x - X_i)`;
* the displacement :math:`r_i = x - X_i` (nearest periodic image), for the moments of forces,
  torques and projections.

The penalization (:mod:`jvortex.bodies.penalization`), the free-body projection
(:mod:`jvortex.bodies.coupling`), the collisions (:mod:`jvortex.bodies.collisions`) and the force
measurement all read these arrays instead of evaluating the shapes again.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp

from jvortex.bodies.levelset import heaviside
from jvortex.bodies.motions import body_acceleration, current_pose
from jvortex.bodies.pose import Pose, displacement
from jvortex.core.grid import Grid, node_coordinates
from jvortex.core.pytrees import pytree_dataclass

__all__ = ["BodyFields", "make_body_fields", "grid_period"]


def grid_period(grid: Grid):
    """Per axis, the box length of a periodic axis or ``None``: bodies see their nearest periodic image."""
    if not any(grid.periodic):
        return None
    return tuple(float(L) if p else None for L, p in zip(grid.length, grid.periodic))



@pytree_dataclass
@dataclasses.dataclass(frozen=True)
class BodyFields:
    r"""Every body's fields on the grid at one time (leading axis: body; module docstring).

    Attributes:
      poses: the stacked :class:`~jvortex.bodies.pose.Pose` of the bodies.
      acceleration, angular_acceleration: :math:`\dot V_i` ``(n, d)`` and :math:`\dot\Omega_i`
        (2-D ``(n,)``, 3-D ``(n, 3)``): exact for prescribed motions, zero for free bodies.
      phi: level sets ``(n, *shape)``.
      chi: masks ``(n, *shape)``.
      ubar: rigid velocities ``(n, d, *shape)``.
      r: displacements from each body's position ``(n, *shape, d)``.
    """

    poses: Any
    acceleration: Any
    angular_acceleration: Any
    phi: Any
    chi: Any
    ubar: Any
    r: Any

    @property
    def n(self) -> int:
        """The number of bodies."""
        return jnp.shape(self.phi)[0]


def make_body_fields(grid: Grid, smoothing: float = 1.5, mask_shift: float = 1.0):
    r"""Return ``fields(bodies, state_poses, t, dtype) -> BodyFields`` on ``grid``.

    ``bodies`` are the :class:`~jvortex.bodies.motions.Body` of the parameters, ``state_poses`` the
    state's stacked poses (free bodies are read from them, prescribed ones from their motion at
    ``t``). The mask is :math:`\chi = H_\varepsilon(\phi - s\varepsilon)` with
    :math:`\varepsilon` = ``smoothing`` :math:`h` and :math:`s` = ``mask_shift``. Node coordinates are
    generated in the traced program (:func:`~jvortex.core.grid.node_coordinates`). Returns ``None``
    for no bodies.
    """
    eps = smoothing * grid.h
    period = grid_period(grid)
    nd = grid.ndim

    def fields(bodies, state_poses: Pose, t, dtype) -> BodyFields | None:
        if not bodies:
            return None
        x = node_coordinates(grid, dtype)
        phis, chis, ubars, rs, ps, accs, alphas = [], [], [], [], [], [], []
        for i, b in enumerate(bodies):
            p = current_pose(b, state_poses, i, t)
            phi = p.level_set(b.shape, x, period).astype(dtype)
            phis.append(phi)
            chis.append(heaviside(phi - mask_shift * eps, eps).astype(dtype))
            ubars.append(p.rigid_velocity(x, period).astype(dtype))
            rs.append(displacement(x, p.position, period))
            a, alpha = body_acceleration(b, t, nd)
            accs.append(jnp.asarray(a, dtype)), alphas.append(jnp.asarray(alpha, dtype))
            ps.append(p)
        stacked = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *ps)
        return BodyFields(stacked, jnp.stack(accs), jnp.stack(alphas), jnp.stack(phis), jnp.stack(chis),
                          jnp.stack(ubars), jnp.stack(rs))

    return fields
