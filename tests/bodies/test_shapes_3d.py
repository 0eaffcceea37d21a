"""The 3-D primitives of :mod:`jvortex.bodies.shapes` (Ellipsoid, Cylinder, Capsule, Torus) and 3-D rotations in
:class:`~jvortex.bodies.shapes.Transformed`: distances against brute force over dense surface samples, signs,
volumes against the fraction of grid nodes inside, first derivatives against central differences (float64)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jvortex.app.cases.base import x64
from jvortex.bodies.pose import quaternion_from_axis_angle, quaternion_to_matrix
from jvortex.bodies.shapes import Ball, Box, Capsule, Cylinder, Ellipsoid, Torus, Transformed

call = jax.jit(lambda s, x: s(x))


def _ellipsoid_surface(a, n=600):
    """Dense samples of the ellipsoid's surface (a Fibonacci sphere stretched by the semi-axes)."""
    i = np.arange(n * n) + 0.5
    z = 1 - 2 * i / (n * n)
    th = np.pi * (1 + 5**0.5) * i
    r = np.sqrt(1 - z * z)
    return np.stack([r * np.cos(th), r * np.sin(th), z], -1) * a


def _brute(q, surface):
    return np.array([np.min(np.linalg.norm(surface - p, axis=-1)) for p in q])


@pytest.mark.x64
@pytest.mark.parametrize("axes", [(1.0, 0.6, 0.3), (0.5, 0.5, 1.5), (2.0, 1.0, 1.0)])
def test_ellipsoid_distance_against_brute_force(axes):
    """Random points inside and outside (and on the shortest axis's plane, the degenerate case): |phi| within the
    surface sampling's resolution of the brute-force distance (never below it by more than round-off: it is the
    true minimum), the sign from the implicit equation; a sphere is r - |x| to round-off."""
    a = np.asarray(axes)
    rng = np.random.default_rng(0)
    q = rng.normal(0, 1.0, (80, 3)) * a
    q[:10, np.argmin(a)] = 0.0  # on the plane of the shortest axis
    q[10] = 0.0  # the centre
    phi = np.asarray(call(Ellipsoid(a), jnp.asarray(q)))
    inside = np.sum((q / a) ** 2, axis=-1) < 1
    np.testing.assert_array_equal(phi > 0, inside)
    surface = _ellipsoid_surface(a)
    spacing = np.sqrt(4 * np.pi * np.max(a) ** 2 / len(surface))
    ref = _brute(q, surface)
    assert np.all(np.abs(phi) <= ref + 1e-12)  # the brute force only overestimates the minimum
    assert np.max(ref - np.abs(phi)) < spacing
    s = Ellipsoid([0.7, 0.7, 0.7])
    np.testing.assert_allclose(np.asarray(call(s, jnp.asarray(q))), 0.7 - np.linalg.norm(q, axis=-1), atol=1e-12)


@pytest.mark.x64
def test_ellipsoid_gradients_match_central_differences():
    """d phi / d x and d phi / d semi-axes at points off the medial axis, against central differences (1e-6)."""
    a = jnp.asarray([1.0, 0.6, 0.3])
    q = jnp.asarray([[1.2, 0.3, -0.2], [0.3, 0.2, 0.1], [-0.1, 0.9, 0.4]])

    def f(x, axes):
        return Ellipsoid(axes)(x)

    gx = jax.vmap(jax.grad(f), in_axes=(0, None))(q, a)
    ga = jax.vmap(jax.grad(f, argnums=1), in_axes=(0, None))(q, a)
    e = 1e-6
    for i in range(3):
        d = jnp.eye(3)[i]
        fdx = (jax.vmap(f, in_axes=(0, None))(q + e * d, a) - jax.vmap(f, in_axes=(0, None))(q - e * d, a)) / (2 * e)
        fda = (jax.vmap(f, in_axes=(0, None))(q, a + e * d) - jax.vmap(f, in_axes=(0, None))(q, a - e * d)) / (2 * e)
        np.testing.assert_allclose(gx[:, i], fdx, atol=1e-7)
        np.testing.assert_allclose(ga[:, i], fda, atol=1e-7)
    np.testing.assert_allclose(np.linalg.norm(gx, axis=-1), 1.0, atol=1e-9)  # |grad phi| = 1 (eikonal)


@pytest.mark.x64
def test_cylinder_capsule_torus_exact_values():
    """Points whose distance is known by construction: on the axis, beyond the caps, by the rims, in the hole."""
    cyl = Cylinder(0.5, 1.0)
    q = jnp.asarray([[0, 0, 0], [0, 0, 1.5], [0.8, 0, 0], [0.8, 0, 1.4], [0.3, 0, 0.9], [0, 0.45, 0]], float)
    np.testing.assert_allclose(call(cyl, q), [0.5, -0.5, -0.3, -0.5, 0.1, 0.05], atol=1e-12)
    cap = Capsule(0.3, 0.5)
    q = jnp.asarray([[0, 0, 0], [0, 0, 1.0], [0.5, 0, 0.2], [0.0, 0.4, 0.7]], float)
    np.testing.assert_allclose(call(cap, q), [0.3, -0.2, -0.2, 0.3 - np.hypot(0.4, 0.2)], atol=1e-12)
    tor = Torus(1.0, 0.25)
    q = jnp.asarray([[1, 0, 0], [0, 0, 0], [0, 1.0, 0.5], [0.6, 0.8, 0.0]], float)
    np.testing.assert_allclose(call(tor, q), [0.25, -0.75, -0.25, 0.25], atol=1e-12)


@pytest.mark.parametrize("shape", [Ellipsoid([0.9, 0.6, 0.4]), Cylinder(0.5, 0.7), Capsule(0.35, 0.45),
                                   Torus(0.6, 0.25), Transformed(Box([0.3, 0.5, 0.8]), [0.05, -0.02, 0.03],
                                                                 orientation=quaternion_from_axis_angle(
                                                                     jnp.asarray([0.3, 0.2, 0.9])))])
def test_volume_is_the_fraction_of_nodes_inside(shape):
    """float32: ``area()`` (the volume) against the count of nodes with phi > 0 on a 96^3 grid of the box
    [-1.2, 1.2]^3, within 1 % (the count's error is of the surface layer, about 1 / 96 relative)."""
    n = 96
    c = (np.arange(n) + 0.5) / n * 2.4 - 1.2
    x = np.stack(np.meshgrid(c, c, c, indexing="ij"), -1).astype(np.float32)
    inside = float(jnp.sum(call(shape, jnp.asarray(x)) > 0)) * (2.4 / n) ** 3
    assert abs(inside / float(shape.area()) - 1) < 0.01


@pytest.mark.x64
def test_transformed_3d_rotation_is_the_rotated_body_frame():
    """``Transformed(shape, offset, orientation=q)``: phi(x) = shape(R(q)^T (x - x0)); a quarter turn about z maps a
    box's half widths (0.3, 0.5, 0.8) to (0.5, 0.3, 0.8); the rotated ellipsoid keeps |grad phi| = 1; gradients
    with respect to the quaternion are finite."""
    box = Box([0.3, 0.5, 0.8])
    qz = quaternion_from_axis_angle(jnp.asarray([0.0, 0.0, np.pi / 2]))
    turned = Transformed(box, [0.1, 0.2, 0.3], orientation=qz)
    rng = np.random.default_rng(1)
    x = jnp.asarray(rng.normal(0, 0.6, (50, 3)))
    np.testing.assert_allclose(call(turned, x), call(Box([0.5, 0.3, 0.8]), x - jnp.asarray([0.1, 0.2, 0.3])),
                               atol=1e-12)
    q = quaternion_from_axis_angle(jnp.asarray([0.4, -0.7, 0.2]))
    e = Transformed(Ellipsoid([1.0, 0.6, 0.3]), [0.0, 0.1, 0.0], orientation=q)
    R = np.asarray(quaternion_to_matrix(q))
    body = (np.asarray(x) - [0.0, 0.1, 0.0]) @ R
    np.testing.assert_allclose(call(e, x), call(Ellipsoid([1.0, 0.6, 0.3]), jnp.asarray(body)), atol=1e-12)
    g = jax.vmap(jax.grad(lambda p: e(p)))(x)
    np.testing.assert_allclose(np.linalg.norm(g, axis=-1), 1.0, atol=1e-9)
    dq = jax.grad(lambda q: Transformed(Ellipsoid([1.0, 0.6, 0.3]), [0.0, 0.1, 0.0], orientation=q)(x[3]))(q)
    assert np.all(np.isfinite(np.asarray(dq))) and float(jnp.abs(dq).max()) > 0


@pytest.mark.parametrize("make, match", [
    (lambda: Ellipsoid([1.0, 0.5]), "semi_axes"),
    (lambda: Ellipsoid([1.0, 0.0, 0.5]), "semi_axes"),
    (lambda: Cylinder(0.0, 1.0), "radius"),
    (lambda: Cylinder(1.0, -1.0), "half_length"),
    (lambda: Capsule(0.5, -0.1), "half_length"),
    (lambda: Torus(0.5, 0.6), "minor_radius"),
    (lambda: Torus(-0.5, 0.1), "major_radius"),
    (lambda: Transformed(Box([1.0, 1.0]), [0.0, 0.0], orientation=[1.0, 0, 0, 0]), "orientation"),
    (lambda: Transformed(Ball(1.0), [0.0, 0.0, 0.0], orientation=[1.0, 0.0, 0.0]), "orientation"),
    (lambda: Transformed(Ball(1.0), [0.0, 0.0, 0.0], orientation=[0.0, 0.0, 0.0, 0.0]), "orientation"),
    (lambda: Ellipsoid([1.0, 1.0, 1.0])(jnp.zeros((4, 2))), "x:"),
])
def test_bad_3d_input_raises(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_float32_values():
    """float32 in, float32 out, within 4 ulp of the float64 value (scale max(1, |x|))."""
    rng = np.random.default_rng(2)
    x = rng.normal(0, 0.8, (40, 3)).astype(np.float32)
    for s in (Ellipsoid([1.0, 0.6, 0.3]), Cylinder(0.5, 0.7), Capsule(0.3, 0.4), Torus(0.6, 0.2)):
        phi = np.asarray(call(s, jnp.asarray(x)))
        assert phi.dtype == np.float32
        with x64(True):
            ref = np.asarray(call(s, jnp.asarray(x, jnp.float64)))
        assert np.max(np.abs(phi - ref) / np.maximum(1.0, np.linalg.norm(x, axis=-1))) < 8 * np.finfo(np.float32).eps
