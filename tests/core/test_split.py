"""Dimension-split transport (:mod:`jvortex.core.split`, ``Config(advection="split")``): the 1-D remesh against
the tensor form, its moments and adjoint, the conservative fold and failures by default; the step's orders in space
and time against fine runs, the 3-D step and the 2-D gradients are ``slow`` (``pytest -m slow``, 70 s)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jvortex as jv
from jvortex.core.remesh import make_remesher
from jvortex.core.split import make_axis_remesher

KERNELS = ("m4p", "lambda42")


def _field_and_shift(g):
    x, y = g.mesh()
    q = np.exp(-(x**2 + y**2) / 0.1)
    s = 2.3 + 1.2 * np.sin(3 * y) * np.cos(2 * x)  # a common shift of 2 cells and up to 1.5 about it
    return x, y, q, s


@pytest.mark.x64
@pytest.mark.parametrize("boundary", ["periodic", "unbounded"])
@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("axis", [0, 1])
def test_a_1d_remesh_is_the_tensor_remesh_of_a_displacement_along_its_axis(boundary, kernel, axis):
    """The 1-D remesh and interpolation along an axis equal the tensor forms given a displacement along that axis
    only (the interpolating kernels are 1 at 0 and 0 at the other nodes), to round-off, wrapped or dropped at the
    edges alike."""
    g = jv.Grid((24, 20), -1.0, (1.0, 2 * 20 / 24 - 1), boundary)
    x, y, q, s = _field_and_shift(g)
    disp = np.zeros((2,) + g.shape)
    disp[axis] = s * g.h
    ar, tr = make_axis_remesher(g, kernel, 2), make_remesher(g, kernel)
    np.testing.assert_allclose(ar.remesh(jnp.asarray(q), jnp.asarray(s), axis), tr.remesh(jnp.asarray(q), jnp.asarray(disp)),
                               atol=1e-14)
    f = np.cos(x) * np.sin(2 * y)
    np.testing.assert_allclose(ar.interpolate(jnp.asarray(f), jnp.asarray(s), axis),
                               tr.interpolate(jnp.asarray(f), jnp.asarray(disp)), atol=1e-14)


@pytest.mark.x64
@pytest.mark.parametrize("kernel, moments", [("m4p", 3), ("lambda42", 5)])
def test_a_1d_remesh_conserves_the_kernels_moments_along_its_axis(kernel, moments):
    """sum q x_a^m is conserved for m below the kernel's order (M4': 0-2, Lambda4,2: 0-4) by a 1-D remesh of a field
    well inside an unbounded box; the next moment is not."""
    g = jv.Grid((32, 24), -1.0, (1.0, 0.5), "unbounded")
    x, y, q, s = _field_and_shift(g)
    q = np.exp(-(x**2 + (y + 0.25) ** 2) / 0.03)
    out = np.asarray(make_axis_remesher(g, kernel, 2).remesh(jnp.asarray(q), jnp.asarray(s - 2.0), 0))
    moved = x + (s - 2.0) * g.h  # where the particles sit before the remesh
    for m in range(moments + 1):
        before, after = np.sum(q * moved**m), np.sum(out * x**m)
        if m < moments:  # measured: 1.7e-12 (M4'), 5.5e-12 (Lambda4,2) for every m
            assert abs(after - before) < 1e-10, (m, before, after)
        else:  # measured: 7.4e-5 (M4', m = 3), 1.8e-6 (Lambda4,2, m = 5)
            assert abs(after - before) > 1e-7, (m, before, after)


@pytest.mark.x64
@pytest.mark.parametrize("axis", [0, 1])
def test_the_conservative_remesh_folds_what_crosses_a_face_back_keeping_sum_and_first_moment(axis):
    """``conservative=True``: a field on the faces of an unbounded box, moved by up to 2.3 cells across them, keeps
    its node sum and first moment along the axis to round-off (the fold onto the last two nodes); the default remesh
    drops what crosses (measured: 4 % of the sum); inside the box the two agree."""
    g = jv.Grid((24, 20), -1.0, (1.0, 2 * 20 / 24 - 1), "unbounded")
    x, y = g.mesh()
    q = np.cos(3 * x) * np.cos(2 * y) + 1.5  # non-zero on every face
    s = 1.1 * np.sin(2 * y + x) + 0.2  # common shift 0, up to 1.3 cells about it, both ways
    c = x if axis == 0 else y
    cons = np.asarray(make_axis_remesher(g, "m4p", 2, conservative=True).remesh(jnp.asarray(q), jnp.asarray(s), axis))
    plain = np.asarray(make_axis_remesher(g, "m4p", 2).remesh(jnp.asarray(q), jnp.asarray(s), axis))
    moved = c + s * g.h
    np.testing.assert_allclose(cons.sum(), q.sum(), rtol=1e-13)
    np.testing.assert_allclose((cons * c).sum(), (q * moved).sum(), rtol=1e-12, atol=1e-11)
    assert abs(plain.sum() - q.sum()) > 1e-2 * abs(q.sum())
    inner = (slice(4, -4), slice(None)) if axis == 0 else (slice(None), slice(4, -4))
    np.testing.assert_allclose(cons[inner], plain[inner], atol=1e-13)


@pytest.mark.x64
def test_the_1d_interpolation_is_the_remeshs_adjoint():
    """<remesh(q), f> = <q, interpolate(f)> on either boundary and axis (what reverse mode and the moments rely on)."""
    rng = np.random.default_rng(0)
    for boundary in ("periodic", "unbounded"):
        g = jv.Grid((16, 12), 0.0, (1.0, 0.75), boundary)
        q, f = rng.standard_normal(g.shape), rng.standard_normal(g.shape)
        s = 1.0 + rng.uniform(-1.5, 1.5, g.shape)
        ar = make_axis_remesher(g, "lambda42", 2)
        for axis in (0, 1):
            lhs = np.sum(np.asarray(ar.remesh(jnp.asarray(q), jnp.asarray(s), axis)) * f)
            rhs = np.sum(q * np.asarray(ar.interpolate(jnp.asarray(f), jnp.asarray(s), axis)))
            assert abs(lhs - rhs) < 1e-12 * abs(lhs), (boundary, axis, lhs, rhs)


def _run(n, dt, T, kernel, advection):
    g = jv.Grid((n, n), 0.0, 2 * math.pi)
    x, y = g.mesh()
    w = np.sin(x) * np.sin(y) + 0.5 * np.cos(2 * x + y)  # unsteady: its own nonlinear evolution, carried by a stream
    cfg = jv.Config(g, kernel=kernel, advection=advection)
    final, _ = jv.simulate(cfg, jv.init_state(cfg, jnp.asarray(w)), jv.make_params(1e-3, dt, u_inf=(0.7, 0.3)),
                           int(round(T / dt)))
    assert not bool(final.failed)
    return np.asarray(final.omega)


@pytest.mark.slow
@pytest.mark.x64
@pytest.mark.parametrize("kernel, slope", [("m4p", 1.8), ("lambda42", 3.0)])
def test_split_step_converges_in_space_at_the_kernels_order(kernel, slope):
    """Against a 128^2 tensor-form run (dt 0.005 to t = 0.25): the split step's error falls with h at the kernel's
    order (measured to t = 1: M4' slopes 1.85, 2.3; Lambda4,2 3.3, 3.9, as the tensor form's 1.9, 2.4 and 3.3, 3.9)."""
    T, dt = 0.25, 0.005
    ref = _run(128, dt, T, kernel, "tensor")
    errs = []
    for n in (16, 32, 64):
        r = ref[:: 128 // n, :: 128 // n]
        errs.append(np.abs(_run(n, dt, T, kernel, "split") - r).max() / np.abs(r).max())
    slopes = np.log2(np.asarray(errs[:-1]) / np.asarray(errs[1:]))
    assert np.all(slopes >= slope), (errs, slopes)


@pytest.mark.slow
@pytest.mark.x64
def test_split_step_is_second_order_in_time():
    """Lambda4,2 against the same grid at dt 0.0025 (to t = 1): at 64^2 errors 2.9e-4, 8.4e-5, 2.2e-5 at dt 0.04, 0.02,
    0.01 (slopes 1.8, 1.9: the Strang splitting with the midpoint velocity; the tensor RK2 step's are 4.7e-4,
    1.6e-4, 5.0e-5); checked at 32^2. A step that froze the start-of-step velocity would be first order."""
    T = 1.0
    ref = _run(32, 0.0025, T, "lambda42", "split")
    errs = [np.abs(_run(32, dt, T, "lambda42", "split") - ref).max() / np.abs(ref).max() for dt in (0.04, 0.02, 0.01)]
    slopes = np.log2(np.asarray(errs[:-1]) / np.asarray(errs[1:]))
    assert np.all(slopes >= 1.7), (errs, slopes)


@pytest.mark.slow
def test_split_3d_taylor_green_follows_the_tensor_step():
    """16^3 Taylor-Green vortex at Re 1600, 10 steps of dt 0.05: the split step (3 axes, stretching at the centre of
    the Strang sequence) stays within 1 % of the tensor step's field (they differ at O(dt^2, h^2)), and conserves
    the mean vorticity."""
    g = jv.Grid((16, 16, 16), 0.0, 2 * math.pi)
    x, y, z = g.mesh()
    w = np.stack([-np.cos(x) * np.sin(y) * np.sin(z), -np.sin(x) * np.cos(y) * np.sin(z),
                  2 * np.sin(x) * np.sin(y) * np.cos(z)]).astype(np.float32)
    out = {}
    for adv in ("tensor", "split"):
        cfg = jv.Config(g, kernel="lambda42", advection=adv)
        final, _ = jv.simulate(cfg, jv.init_state(cfg, jnp.asarray(w)), jv.make_params(1 / 1600, 0.05, ndim=3), 10)
        assert not bool(final.failed)
        out[adv] = np.asarray(final.omega)
    assert np.abs(out["split"] - w).max() > 0.05  # it moved
    assert np.abs(out["split"] - out["tensor"]).max() < 0.01 * np.abs(w).max()
    assert np.abs(out["split"].mean(axis=(1, 2, 3))).max() < 1e-6


def test_split_overflow_is_a_failure():
    """A displacement beyond max_shift cells about the common shift fails the run as the tensor form does."""
    g = jv.Grid((32, 32), 0.0, 2 * math.pi)
    x, y = g.mesh()
    cfg = jv.Config(g, advection="split")
    state = jv.init_state(cfg, jnp.asarray(2 * np.sin(x) * np.sin(y), jnp.float32))
    with pytest.raises(jv.SimulationError, match="max_shift=2"):
        jv.simulate(cfg, state, jv.make_params(0.01, 1.0), 2)
    with pytest.raises(ValueError, match="advection='rk3'"):
        jv.Config(g, advection="rk3")


@pytest.mark.x64
@pytest.mark.slow  # 17 s; the 3-D default (split) step's gradients run by default (tests/solver/test_gradients_3d.py)
def test_split_step_gradients_match_central_differences():
    """d/d(u_inf_x) and d/d(nu) of a scalar of 5 split steps, reverse mode against central differences (float64)."""
    g = jv.Grid((16, 16), 0.0, 2 * math.pi)
    x, y = g.mesh()
    cfg = jv.Config(g, kernel="lambda42", advection="split")
    state = jv.init_state(cfg, jnp.asarray(np.sin(x) * np.sin(y) + 0.5 * np.cos(2 * x + y)))
    weight = jnp.asarray(np.cos(x + 2 * y))

    def J(ux, nu):
        params = jv.make_params(nu, 0.05, u_inf=jnp.stack([ux, jnp.asarray(0.3)]))
        final, _ = jv.simulate(cfg, state, params, 5, on_failure="flag")
        return jnp.sum(final.omega * weight)

    ux, nu = jnp.asarray(0.7), jnp.asarray(0.01)
    grads = jax.grad(J, argnums=(0, 1))(ux, nu)
    for k, e in ((0, 1e-5), (1, 1e-6)):
        a = [ux, nu]
        hi, lo = list(a), list(a)
        hi[k], lo[k] = a[k] + e, a[k] - e
        fd = (J(*hi) - J(*lo)) / (2 * e)
        assert abs(float(grads[k]) - float(fd)) < 1e-6 * max(1.0, abs(float(fd))), (k, grads[k], fd)
