"""One pose type for 2-D and 3-D: rotations of level sets, rigid velocities, exact orientation updates."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jvortex as jv
from jvortex.bodies import pose as P
from jvortex.bodies.shapes import Box, Ellipse


def rodrigues(axis, angle):
    """Rotation matrix about a unit axis by Rodrigues' formula (numpy, float64): the reference."""
    n = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -n[2], n[1]], [n[2], 0, -n[0]], [-n[1], n[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def test_2d_level_set_at_a_pose_is_the_shape_in_the_body_frame():
    """phi(x) = phi_0(R(theta)^T (x - X)) for a rotated, moved ellipse, against the rotation written out."""
    theta, X = 0.7, np.array([0.3, -0.2])
    pose = jv.Pose(jnp.asarray(X, jnp.float32), jnp.float32(theta), jnp.zeros(2, jnp.float32), jnp.float32(0))
    shape = Ellipse(1.5, 0.75)
    x = np.random.default_rng(0).uniform(-2, 2, (200, 2))
    c, s = math.cos(theta), math.sin(theta)
    body = np.stack([c * (x[:, 0] - X[0]) + s * (x[:, 1] - X[1]), -s * (x[:, 0] - X[0]) + c * (x[:, 1] - X[1])], -1)
    got = pose.level_set(shape, jnp.asarray(x, jnp.float32))
    np.testing.assert_allclose(got, shape(jnp.asarray(body, jnp.float32)), atol=2e-6)
    # the point X + R e_x (on the major axis, 1.5 from the centre) is on the surface
    on = X + 1.5 * np.array([c, s])
    assert abs(float(pose.level_set(shape, jnp.asarray(on[None], jnp.float32))[0])) < 1e-5


def test_3d_level_set_rotated_by_a_quaternion():
    """A box turned by a unit quaternion about an oblique axis: phi_0(R^T (x - X)) with R from Rodrigues."""
    axis, angle = np.array([1.0, 2.0, -0.5]), 1.1
    q = P.quaternion_from_axis_angle(jnp.asarray(axis, jnp.float32), jnp.float32(angle))
    assert float(jnp.linalg.norm(q)) == pytest.approx(1.0, abs=1e-6)
    R = rodrigues(axis, angle)
    np.testing.assert_allclose(P.quaternion_to_matrix(q), R, atol=1e-6)
    X = np.array([0.2, -0.1, 0.4])
    pose = jv.Pose(jnp.asarray(X, jnp.float32), q, jnp.zeros(3, jnp.float32), jnp.zeros(3, jnp.float32))
    box = Box(jnp.asarray([0.9, 0.5, 0.3], jnp.float32))
    x = np.random.default_rng(1).uniform(-1.5, 1.5, (500, 3))
    want = box(jnp.asarray((x - X) @ R, jnp.float32))  # rows: R^T (x - X)
    np.testing.assert_allclose(pose.level_set(box, jnp.asarray(x, jnp.float32)), want, atol=3e-6)
    # a corner of the box, carried by the rotation, is on the surface of the posed box
    corner = X + R @ np.array([0.9, 0.5, 0.3])
    assert abs(float(pose.level_set(box, jnp.asarray(corner[None], jnp.float32))[0])) < 1e-5


def test_quaternion_product_composes_rotations():
    qa = P.quaternion_from_axis_angle(jnp.asarray([0.0, 0.0, 1.0]), 0.4)
    qb = P.quaternion_from_axis_angle(jnp.asarray([1.0, 1.0, 0.0]), -0.9)
    Rab = P.quaternion_to_matrix(P.quaternion_multiply(qa, qb))
    np.testing.assert_allclose(Rab, rodrigues([0, 0, 1], 0.4) @ rodrigues([1, 1, 0], -0.9), atol=1e-6)


def test_rigid_velocity_of_a_spinning_body():
    """V + Omega x r in 3-D and 2-D, against the cross product written out; a rigid field has no divergence."""
    rng = np.random.default_rng(2)
    V, W = rng.normal(size=3), rng.normal(size=3)
    X = rng.normal(size=3)
    pose = jv.Pose(jnp.asarray(X), jnp.asarray([1.0, 0, 0, 0]), jnp.asarray(V), jnp.asarray(W))
    x = rng.uniform(-1, 1, (100, 3))
    u = np.asarray(pose.rigid_velocity(jnp.asarray(x)))
    np.testing.assert_allclose(u.T, V + np.cross(W, x - X), rtol=1e-5, atol=1e-5)
    # 2-D: Omega z x r = Omega (-r_y, r_x)
    p2 = jv.Pose(jnp.asarray(X[:2]), jnp.asarray(0.3), jnp.asarray(V[:2]), jnp.asarray(W[2]))
    u2 = np.asarray(p2.rigid_velocity(jnp.asarray(x[:, :2])))
    r = x[:, :2] - X[:2]
    np.testing.assert_allclose(u2.T, V[:2] + W[2] * np.stack([-r[:, 1], r[:, 0]], -1), rtol=1e-5, atol=1e-5)
    # the divergence of the rigid field is zero (Jacobian antisymmetric): jax.jacfwd at a point
    J = jax.jacfwd(lambda y: pose.rigid_velocity(y[None])[:, 0])(jnp.asarray(x[0]))
    np.testing.assert_allclose(J + J.T, 0, atol=1e-6)


def test_orientation_advance_is_exact_and_stays_normalised():
    """10,000 float32 steps at constant Omega: the quaternion is the rotation by |Omega| t and |q| = 1."""
    W = jnp.asarray([0.3, -1.2, 0.7], jnp.float32)
    dt, n = 1e-3, 10_000
    q0 = jnp.asarray([1.0, 0, 0, 0], jnp.float32)
    q = jax.lax.fori_loop(0, n, lambda i, q: P.advance_orientation(q, W, jnp.float32(dt), 3), q0)
    assert float(jnp.linalg.norm(q)) == pytest.approx(1.0, abs=2e-6)
    angle = float(np.linalg.norm(W)) * dt * n
    np.testing.assert_allclose(P.quaternion_to_matrix(q), rodrigues(np.asarray(W), angle), atol=2e-4)
    # 2-D: the angle adds
    assert float(P.advance_orientation(jnp.float32(0.5), jnp.float32(2.0), 0.25, 2)) == pytest.approx(1.0)


def test_rotation_vector_map_is_smooth_at_zero():
    g = jax.jacfwd(lambda v: P.quaternion_from_axis_angle(v))(jnp.zeros(3))
    assert np.all(np.isfinite(g))
    np.testing.assert_allclose(g[1:], 0.5 * np.eye(3), atol=1e-7)  # d(sin(a/2) n)/dv = I/2 at 0


def test_stacked_poses_index_and_advance():
    p = jv.Pose.at_rest(jnp.zeros((4, 3)))
    assert p.orientation.shape == (4, 4) and p.angular_velocity.shape == (4, 3)
    p = jv.Pose(p.position, p.orientation, jnp.ones((4, 3)), jnp.zeros((4, 3)).at[:, 2].set(1.0))
    moved = p.advance(0.5)
    np.testing.assert_allclose(moved.position, 0.5)
    np.testing.assert_allclose(jnp.linalg.norm(moved.orientation, axis=-1), 1.0, atol=1e-6)
    assert moved[2].position.shape == (3,)
    with pytest.raises(AttributeError, match="quaternion"):
        _ = p.angle


def test_body_pose_of_a_rotating_motion():
    """Rotating motion: the pose's angle and angular velocity are the motion's, by jax.jvp."""
    b = jv.Body(Ellipse(1.0, 0.5), jv.Rotating(jnp.asarray([0.1, 0.2]), 2.0, 0.3))
    from jvortex.bodies.motions import body_pose

    pose = body_pose(b, 0.5)
    assert float(pose.orientation) == pytest.approx(0.3 + 2.0 * 0.5)
    assert float(pose.angular_velocity) == pytest.approx(2.0)
    np.testing.assert_allclose(pose.velocity, 0.0, atol=1e-12)
