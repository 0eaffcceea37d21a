"""The three stretching forms: their algebra, their agreement on a solenoidal field and what each conserves
when the vorticity is not solenoidal."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

import jvortex as jv
from jvortex.core import stretching


def test_transpose_differs_from_classical_by_omega_cross_curl_u():
    """(grad u)^T omega - (omega . grad) u = omega x (curl u), with grad_u[i, j] = d_j u_i: checks the index
    order of both contractions on random arrays."""
    rng = np.random.default_rng(0)
    w = rng.standard_normal((3, 5))
    g = rng.standard_normal((3, 3, 5))
    curl = np.stack([g[2, 1] - g[1, 2], g[0, 2] - g[2, 0], g[1, 0] - g[0, 1]])
    got = stretching.from_gradient(jnp.asarray(w), jnp.asarray(g), "transpose") - \
        stretching.from_gradient(jnp.asarray(w), jnp.asarray(g), "classical")
    np.testing.assert_allclose(got, np.cross(w, curl, axis=0), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(stretching.from_gradient(jnp.asarray(w), jnp.asarray(g), "classical"),
                               np.einsum("jp,ijp->ip", w, g), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(stretching.conservative_flux(jnp.asarray(w), jnp.asarray(w[::-1])),
                               np.einsum("jp,ip->ijp", w, w[::-1]), rtol=1e-6)


def _taylor_green(g):
    x, y, z = g.mesh()
    return np.stack([-np.cos(x) * np.sin(y) * np.sin(z), -np.sin(x) * np.cos(y) * np.sin(z),
                     2 * np.sin(x) * np.sin(y) * np.cos(z)])


def _one_step(g, omega, form, **kw):
    config = jv.Config(g, stretching=form, **kw)
    out = jv.make_step(config)(jv.init_state(config, jnp.asarray(omega, jnp.float32)), jv.make_params(1e-9, 0.05, ndim=3))
    return np.asarray(out.omega, np.float64)


def test_the_forms_agree_as_terms_on_a_solenoidal_field():
    """On the Taylor-Green vortex (solenoidal, band-limited on 16^3) the three terms, formed from the spectral
    velocity and gradient as the periodic step forms them, agree to float32 round-off; on a field with a gradient
    part added they do not (the forms differ by u (div omega) and omega x (curl u - omega))."""
    from jvortex.core import spectral
    from jvortex.core.poisson import make_velocity_solver

    g = jv.Grid((16, 16, 16), 0.0, 2 * math.pi)
    x, y, z = g.mesh()
    solver = make_velocity_solver(g)

    def terms(w):
        w = jnp.asarray(w, jnp.float32)
        uh = solver.transform(spectral.rfft(g, w))
        u = spectral.irfft(g, uh, jnp.float32)
        grad = spectral.gradient(g, uh, jnp.float32)
        fh = spectral.rfft(g, stretching.conservative_flux(w, u))
        cons = spectral.irfft(g, sum(spectral.derivative(g, fh[:, j], j) for j in range(3)), jnp.float32)
        return [np.asarray(stretching.from_gradient(w, grad, f)) for f in ("classical", "transpose")] + [np.asarray(cons)]

    w = _taylor_green(g)
    classical, transpose, conservative = terms(w)
    scale = np.abs(classical).max()
    assert scale > 0.1
    assert np.abs(transpose - classical).max() < 1e-5 * scale
    assert np.abs(conservative - classical).max() < 1e-5 * scale
    bad = w + np.stack([np.cos(x) * np.cos(y) * np.cos(z), -np.sin(x) * np.sin(y) * np.cos(z),
                        -np.sin(x) * np.cos(y) * np.sin(z)])
    classical, transpose, conservative = terms(bad)
    assert np.abs(transpose - classical).max() > 1e-2 * scale
    assert np.abs(conservative - classical).max() > 1e-2 * scale


@pytest.mark.slow
def test_the_forms_agree_on_a_solenoidal_field():
    """On the Taylor-Green vortex (solenoidal, resolved on 16^3) one step with each form gives the same field to
    float32 round-off and the forms' truncation (measured 1e-7 in float64). Slow (three 3-D step compiles, 60 s):
    the terms' agreement runs by default (``test_the_forms_agree_as_terms_on_a_solenoidal_field``)."""
    g = jv.Grid((16, 16, 16), 0.0, 2 * math.pi)
    w = _taylor_green(g)
    ref = _one_step(g, w, "classical")
    assert np.abs(ref - w).max() > 1e-2  # the step does move it
    for form in ("transpose", "conservative"):
        assert np.abs(_one_step(g, w, form) - ref).max() < 1e-5 * np.abs(w).max(), form


def _total_vorticity_check(slow):
    """omega = Taylor-Green + grad(g), g = sin x cos y cos z, not reprojected: the classical form changes
    int omega by -dt int u (div omega) (measured 9.4e-3 of max|omega| x the box in one step); the conservative
    form, a divergence on the grid, keeps it to round-off (3e-9 with the 3-D default, the dimension-split step,
    whose stretching acts on the nodes; 1.2e-6 with the tensor RK2 step, whose second stage interpolates it), and
    so does the transpose form here (3e-10; tensor: 3.5e-6)."""
    g = jv.Grid((16, 16, 16), 0.0, 2 * math.pi)
    x, y, z = g.mesh()
    grad = np.stack([np.cos(x) * np.cos(y) * np.cos(z), -np.sin(x) * np.sin(y) * np.cos(z),
                     -np.sin(x) * np.cos(y) * np.sin(z)])
    w = _taylor_green(g) + grad
    scale = np.abs(w).max() * (2 * math.pi) ** 3

    def total(f):
        return np.abs(f.sum(axis=(1, 2, 3)) * g.cell_volume).max() / scale

    assert total(w) < 1e-12
    assert total(_one_step(g, w, "conservative", reproject_every=0)) < 1e-7
    assert total(_one_step(g, w, "classical", reproject_every=0)) > 1e-3
    if slow:
        assert total(_one_step(g, w, "transpose", reproject_every=0)) < 1e-7
        assert total(_one_step(g, w, "conservative", reproject_every=0, advection="tensor")) < 1e-5


def test_the_classical_form_alone_changes_the_total_vorticity_of_a_non_solenoidal_field():
    """The split step, classical against conservative (the rest under ``-m slow``)."""
    _total_vorticity_check(slow=False)


@pytest.mark.slow
def test_the_transpose_form_and_the_tensor_step_keep_the_total_vorticity_of_a_non_solenoidal_field():
    """The transpose form with the split step, the conservative form with the tensor RK2 step."""
    _total_vorticity_check(slow=True)


def test_unknown_form_is_refused():
    with pytest.raises(ValueError, match="stretching='upwind'"):
        jv.Config(jv.Grid((16, 16, 16), 0.0, 1.0), stretching="upwind")


@pytest.mark.x64
def test_the_central_conservative_form_keeps_the_sum_and_gives_half_sum_u_cross_omega_to_the_impulse():
    """:func:`~jvortex.core.stretching.conservative_central` on random fields filling an uneven box (faces included):
    the node sum of S zero and 1/2 sum x x S = 1/2 sum u x omega to round-off (the fold of the layer beyond the box
    keeps both)."""
    from jvortex.core.stretching import conservative_central

    rng = np.random.default_rng(3)
    shape, h = (9, 8, 10), (0.1, 0.1, 0.1)
    w, u = (jnp.asarray(rng.standard_normal((3,) + shape)) for _ in range(2))
    S = np.asarray(conservative_central(w, u, h))
    x = np.meshgrid(*[0.3 + np.arange(n) * 0.1 for n in shape], indexing="ij")

    def half_x_cross(f):
        return 0.5 * np.array([(x[1] * f[2] - x[2] * f[1]).sum(), (x[2] * f[0] - x[0] * f[2]).sum(),
                               (x[0] * f[1] - x[1] * f[0]).sum()])

    assert np.abs(S.sum(axis=(1, 2, 3))).max() < 1e-12
    np.testing.assert_allclose(half_x_cross(S), 0.5 * np.asarray(jnp.cross(u, w, axis=0)).sum(axis=(1, 2, 3)), atol=1e-12)
