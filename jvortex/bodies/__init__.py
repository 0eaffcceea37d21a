"""Immersed rigid bodies: what they are, where they are, and what they do to the flow.

* :mod:`~jvortex.bodies.shapes` — signed distance functions (φ > 0 inside) as pytrees;
* :mod:`~jvortex.bodies.levelset` — smoothed Heaviside, delta functions, surface integrals;
* :mod:`~jvortex.bodies.pose` — the :class:`~jvortex.bodies.pose.Pose` of a body in 2-D and 3-D
  (angle or unit quaternion), rotations, the level set at a pose and the rigid velocity field;
* :mod:`~jvortex.bodies.motions` — :class:`~jvortex.bodies.motions.Body` and its motions (prescribed or free);
* :mod:`~jvortex.bodies.fields` — the body fields of one step (φ, χ, ū), computed once and shared;
* :mod:`~jvortex.bodies.penalization` — implicit Brinkman penalization and the momentum-exchange forces;
* :mod:`~jvortex.bodies.coupling` — two-way coupling: the rigid projection of free bodies;
* :mod:`~jvortex.bodies.collisions` — the level-set collision model;
* :mod:`~jvortex.bodies.outflow` — damping of the vorticity that leaves an unbounded box.

Imports only :mod:`jvortex.core`.
"""

from jvortex.bodies.motions import (
    Body,
    ConstantVelocity,
    Fixed,
    Free,
    ImpulsiveStart,
    Kinematics,
    Oscillating,
    Pose,
    Rotating,
    Sliding,
)

__all__ = ["Body", "ConstantVelocity", "Fixed", "Free", "ImpulsiveStart", "Kinematics", "Oscillating", "Pose", "Rotating",
           "Sliding"]
