"""Prescribed rigid motions and the exactly moving level set."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import EPS32

import jvortex as jv
from jvortex.bodies import motions as B
from jvortex.bodies.shapes import Box, Circle, Ellipse


def test_fixed_and_constant_velocity():
    b = jv.Body(Circle(0.5), jv.Fixed(jnp.array([1.0, 2.0]), 0.3))
    X, th = B.pose(b, 4.0)
    np.testing.assert_allclose(X, [1, 2])
    assert float(th) == pytest.approx(0.3)
    V, w = B.velocity(b, 4.0)
    np.testing.assert_allclose(V, 0)
    assert float(w) == 0
    b = jv.Body(Circle(0.5), jv.ConstantVelocity(jnp.array([1.0, 2.0]), jnp.array([0.5, -1.0])))
    np.testing.assert_allclose(B.pose(b, 2.0)[0], [2.0, 0.0])
    np.testing.assert_allclose(B.velocity(b, 2.0)[0], [0.5, -1.0])
    np.testing.assert_allclose(B.acceleration(b, 2.0)[0], 0, atol=1e-14)


def test_impulsive_start_moves_from_t_start():
    m = jv.ImpulsiveStart(jnp.zeros(2), jnp.array([1.0, 0.0]), t_start=1.0)
    b = jv.Body(Circle(0.5), m)
    np.testing.assert_allclose(B.pose(b, 0.5)[0], 0)
    np.testing.assert_allclose(B.velocity(b, 0.5)[0], 0)
    np.testing.assert_allclose(B.velocity(b, 1.0)[0], [1, 0])  # at t_start the body moves
    np.testing.assert_allclose(B.pose(b, 3.0)[0], [2, 0])


def test_oscillating_exact_derivatives():
    A, f, ph = jnp.array([0.2, 0.0]), 0.7, 0.3
    b = jv.Body(Circle(0.5), jv.Oscillating(jnp.zeros(2), A, f, ph))
    for t in (0.0, 0.4, 1.3):
        w = 2 * np.pi * f
        # float32: A sin(w t + phase) and its derivatives by jvp; the phase (up to 6 here) is rounded first, which
        # moves them by an ulp of the phase times A w^k
        tol = 4 * EPS32 * max(1.0, w * t + ph) * float(np.max(np.abs(A)))
        np.testing.assert_allclose(B.pose(b, t)[0], A * np.sin(w * t + ph), atol=tol)
        np.testing.assert_allclose(B.velocity(b, t)[0], A * w * np.cos(w * t + ph), atol=tol * w)
        np.testing.assert_allclose(B.acceleration(b, t)[0], -A * w**2 * np.sin(w * t + ph), atol=tol * w**2)


def test_level_set_moves_exactly_with_rotation_and_translation():
    shape = Ellipse(1.0, 0.4)
    b = jv.Body(shape, jv.Rotating(jnp.array([0.5, -0.2]), 0.8, 0.1))
    rng = np.random.default_rng(0)
    x = jnp.asarray(rng.uniform(-2, 2, (50, 2)))
    t = 1.7
    theta = 0.1 + 0.8 * t
    c, s = np.cos(theta), np.sin(theta)
    y = (np.asarray(x) - [0.5, -0.2]) @ np.array([[c, -s], [s, c]])  # rows R^T (x - X)
    # float32: R^T (x - X) and the ellipse's distance, a few ulp of |x| <= 3 each
    tol = 16 * EPS32 * 3
    np.testing.assert_allclose(B.level_set(b, x, t), shape(jnp.asarray(y)), atol=tol)
    # a point fixed in the body frame keeps its level-set value as the body turns
    p_body = jnp.array([0.3, 0.1])
    for t in (0.0, 0.9, 2.5):
        th = 0.1 + 0.8 * t
        R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
        xp = jnp.asarray(R @ np.asarray(p_body) + [0.5, -0.2])
        assert float(B.level_set(b, xp[None], t)[0]) == pytest.approx(float(shape(p_body[None])[0]), abs=tol)


def test_rigid_velocity_of_rotation():
    b = jv.Body(Box(jnp.array([0.5, 0.3])), jv.Rotating(jnp.array([1.0, 0.0]), 2.0))
    x = jnp.array([[2.0, 0.0], [1.0, 1.0]])
    u = B.rigid_velocity(b, x, 0.3)  # (d, n)
    np.testing.assert_allclose(u[:, 0], [0.0, 2.0], atol=1e-14)
    np.testing.assert_allclose(u[:, 1], [-2.0, 0.0], atol=1e-14)


@pytest.mark.x64
def test_pose_is_differentiable_in_motion_parameters():
    def x_at(f):
        b = jv.Body(Circle(0.5), jv.Oscillating(jnp.zeros(2), jnp.array([0.3, 0.0]), f))
        return B.pose(b, 0.8)[0][0]

    g = jax.grad(x_at)(0.4)
    e = 1e-6
    fd = (x_at(0.4 + e) - x_at(0.4 - e)) / (2 * e)
    assert float(g) == pytest.approx(float(fd), rel=1e-7)
