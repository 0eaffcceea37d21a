"""The directional gradient check (jvortex.workflows.gradcheck) and Mosaic's ns-grid check on jvortex.

Mosaic's figures on this check (best-eps median relative error, float32):
INS.jl 9.0e-6, PhiFlow 9.6e-6, Warp-NS 3.1e-5, XLB 7.2e-5, jax-cfd 4.9e-4,
PICT 7.2e-4; its pass marks are cosine >= 0.99 and 1e-3.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jvortex.app.cases.base import x64
from jvortex.workflows import gradcheck as gc
from jvortex.workflows.gradcheck import directional_check

KEY = jax.random.PRNGKey(0)


def analytic(x):
    """A smooth, non-quadratic function of a pytree with an integer leaf that is held fixed."""
    a, (b, n) = x["a"], x["bn"]
    return jnp.sum(jnp.sin(a) * a) + jnp.sum(jnp.exp(0.3 * b)) * n + jnp.sum(a[:2] * b)


def analytic_x():
    rng = np.random.default_rng(3)
    return {"a": jnp.asarray(rng.normal(size=5)), "bn": (jnp.asarray(rng.normal(size=2)), 3)}


@pytest.mark.x64
def test_exact_gradient_passes():
    res = directional_check(analytic, analytic_x(), KEY, 8, epsilons=(1e-1, 1e-3, 1e-5), jit=False)
    assert res.fd.shape == res.rel_error.shape == (3, 8) and res.ad.shape == (8,)
    assert res.best_median_rel_error < 1e-9, res.table()
    assert res.best_cosine > 1 - 1e-14
    assert res.best_epsilon in (1e-3, 1e-5)
    assert res.passed(min_cosine=0.999999, max_rel_error=1e-8)
    # the central-difference error is O(h^2): 1e-1 -> 1e-3 lowers it by ~1e4
    assert res.median_rel_error[0] > 1e3 * res.median_rel_error[1]
    # f(x) is reported, in float64
    assert res.value == pytest.approx(float(analytic(analytic_x())), rel=1e-15)
    assert res.dtype == "float64"


def _wrong_grad(factor=None, flip=None):
    """f(x) = sum(x**3) / 3 whose custom VJP scales the gradient by ``factor`` or flips the sign of ``flip``."""

    @jax.custom_vjp
    def f(x):
        return jnp.sum(x**3) / 3

    def fwd(x):
        return f(x), x

    def bwd(x, ct):
        g = x**2
        if factor is not None:
            g = factor * g
        if flip is not None:
            g = g.at[flip].multiply(-1.0)
        return (ct * g,)

    f.defvjp(fwd, bwd)
    return f


@pytest.mark.x64
def test_wrong_gradient_is_detected():
    x = jnp.linspace(0.5, 1.5, 6)
    good = directional_check(_wrong_grad(factor=1.0), x, KEY, 10, epsilons=(1e-3, 1e-5), jit=False)
    assert good.passed(0.999999, 1e-8)
    twice = directional_check(_wrong_grad(factor=2.0), x, KEY, 10, epsilons=(1e-3, 1e-5), jit=False)
    # a uniformly scaled gradient keeps cosine 1: only the relative error sees it (|f - 2f| / |2f| = 1/2)
    assert twice.best_median_rel_error == pytest.approx(0.5, rel=1e-6)
    assert twice.best_cosine > 1 - 1e-12
    assert not twice.passed()
    flipped = directional_check(_wrong_grad(flip=5), x, KEY, 10, epsilons=(1e-3, 1e-5), jit=False)
    assert flipped.best_cosine < 0.9
    assert not flipped.passed()


@pytest.mark.x64
def test_random_directions_are_mosaics():
    """A single array gets Mosaic's directions: normal(split(key, n)[k]) in float32, unit norm."""
    x = jnp.zeros((4, 3), jnp.float64)
    ds = gc.random_directions(x, jax.random.PRNGKey(42), 3)
    for k, d in zip(jax.random.split(jax.random.PRNGKey(42), 3), ds):
        v = jax.random.normal(k, (4, 3), jnp.float32)
        np.testing.assert_allclose(np.asarray(d), np.asarray(v / jnp.linalg.norm(v)), rtol=1e-6)
        assert d.dtype == jnp.float64 and float(jnp.linalg.norm(d)) == pytest.approx(1.0, rel=1e-14)
    # pytrees: unit norm over all floating leaves, zeros on the others
    tree = gc.random_directions(analytic_x(), KEY, 2)[1]
    leaves = jax.tree_util.tree_leaves(tree)
    assert float(sum(jnp.sum(jnp.asarray(leaf, float) ** 2) for leaf in leaves)) == pytest.approx(1.0, rel=1e-12)
    assert int(leaves[2]) == 0


@pytest.mark.x64
def test_given_directions_and_absolute_scale():
    """Explicit directions are normalised; scale=1 makes epsilons absolute steps."""
    f = lambda x: jnp.sum(x**2)  # noqa: E731
    x = jnp.array([1.0, 2.0])
    res = directional_check(f, x, [jnp.array([3.0, 0.0]), jnp.array([0.0, -1.0])], epsilons=(0.5,), scale=1.0,
                            jit=False)
    np.testing.assert_allclose(res.ad, [2.0, -4.0], rtol=1e-15)  # grad (2, 4) on e_x and -e_y
    np.testing.assert_allclose(res.fd[0], [2.0, -4.0], rtol=1e-14)  # exact for a quadratic
    np.testing.assert_allclose(res.steps, [0.5])
    res = directional_check(f, x, 7, 3, epsilons=(0.5,), jit=False)
    assert res.steps[0] == pytest.approx(0.5 * np.sqrt(2.5))  # RMS of (1, 2)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(f=lambda x: x * 2), r"shape \(3,\)"),
        (dict(f=lambda x: (x**2).sum() > 0), "dtype bool"),
        (dict(f=lambda x: (x, x)), "returned tuple"),
        (dict(f=lambda x: jnp.sum(x) * jnp.nan), "must be finite"),
        (dict(f=3.0), "callable"),
        (dict(x={"n": 3, "m": np.arange(2)}), "no floating leaves"),
        (dict(x=jnp.ones(2, jnp.complex64)), "complex"),
        (dict(epsilons=()), "epsilons"),
        (dict(epsilons=(1e-3, 0.0)), "epsilons"),
        (dict(epsilons=(1e-3, -1.0)), "epsilons"),
        (dict(epsilons=(np.nan,)), "epsilons"),
        (dict(epsilons=[[1e-3]]), "epsilons"),
        (dict(epsilons="small"), "epsilons"),
        (dict(n_directions=0), "n_directions=0"),
        (dict(n_directions=2.5), "n_directions=2.5"),
        (dict(scale=0.0), "scale=0.0"),
        (dict(scale="max"), "scale='max'"),
        (dict(x=jnp.zeros(3)), "RMS of x"),
        (dict(key_or_directions=[]), "key_or_directions"),
        (dict(key_or_directions=[jnp.zeros(3)]), "nonzero"),
        (dict(key_or_directions=[jnp.ones(4)]), r"shape \(4,\)"),
        (dict(key_or_directions=[(jnp.ones(3),)]), "tree structure"),
    ],
)
def test_errors(kwargs, match):
    args = dict(f=lambda x: jnp.sum(x**2), x=jnp.arange(1.0, 4.0), key_or_directions=KEY, n_directions=2,
                epsilons=(1e-3,), jit=False)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        directional_check(**args)


@pytest.mark.x64
def test_multimode_field_is_mosaics():
    """Divergence-free, max speed 0.3, and RMS 0.0713: eps = 5 is Mosaic's abs_eps 0.36."""
    v = np.asarray(gc.mosaic_multimode(16, dtype=jnp.float64))[:, :, 0, :]
    assert v.shape == (16, 16, 2) and gc.mosaic_multimode().dtype == jnp.float32
    assert np.sqrt((v**2).sum(-1)).max() == pytest.approx(0.3, rel=1e-6)
    assert 5 * np.sqrt(np.mean(v**2)) == pytest.approx(0.36, rel=0.02)
    k = np.fft.fftfreq(16, 1 / 16)
    kx, ky = np.meshgrid(k, k, indexing="ij")
    div = np.fft.ifft2(1j * kx * np.fft.fft2(v[..., 0]) + 1j * ky * np.fft.fft2(v[..., 1]))
    assert np.abs(div).max() < 1e-6 and abs(v.mean()) < 1e-8


def _wide_dtypes(jaxpr):
    """Primitives of ``jaxpr`` (and its sub-jaxprs) that produce a nonempty float64 or complex128 value.

    (``init_state`` builds empty float64 body arrays on the host for its checks when there are no bodies:
    size 0, no numbers, so they are not counted.)
    """
    found = set()

    def walk(j):
        for eqn in j.eqns:
            if any(getattr(v.aval, "dtype", None) in (jnp.float64, jnp.complex128) and v.aval.size
                   for v in eqn.outvars):
                found.add(eqn.primitive.name)
            for p in eqn.params.values():
                for s in p if isinstance(p, (list, tuple)) else (p,):
                    if hasattr(s, "jaxpr") and hasattr(s, "consts"):
                        walk(s.jaxpr)
                    elif hasattr(s, "eqns"):
                        walk(s)

    walk(jaxpr.jaxpr)
    return found


@pytest.fixture(scope="module")
def mosaic32():
    """Mosaic's check (N 16, nu 1e-3, dt 0.05, 20 steps, 20 directions, its eps sweep) in float32 (~15 s of CPU),
    with x64 off as Mosaic ran it (whatever the precision of the first test that asks for it)."""
    with x64(False):
        return gc.mosaic_check(jnp.float32)


@pytest.fixture(scope="module")
def mosaic64():
    """The same in float64: another ~14 s of CPU, so only the slow tests use it.

    Also run by ``python -m jvortex.workflows.gradcheck --dtype float64``.
    """
    with x64(True):
        return gc.mosaic_check(jnp.float64)


@pytest.mark.x64  # with x64 on, the float32 problem must not widen (with x64 off nothing can)
def test_mosaic_problem_stays_float32():
    J, v0 = gc.mosaic_problem(jnp.float32)
    assert v0.dtype == jnp.float32
    assert _wide_dtypes(jax.make_jaxpr(J)(v0)) == set()
    assert _wide_dtypes(jax.make_jaxpr(jax.grad(J))(v0)) == set()


def test_mosaic_check_float32(mosaic32):
    """float32, as Mosaic ran it. README: best-eps median 4.8e-5 at eps = 1, 1 - cosine 2.3e-9, 4.0e-4 at eps = 0.1
    (the staged step); the median moves with the round-off of the objective, not with the gradient (6.2e-5 and
    9.6e-5 on earlier trees), so it is bounded, not pinned.

    The goal of 1e-5 is not met in float32 and is not asserted: at eps = 1 the
    central difference's truncation error is 6.9e-5 (the float64 run shows it:
    the map is nonlinear at that step), and at eps = 0.1 the float32 round-off
    of the forward run (2.7e-6 relative in the final field) makes 3.7e-4. The
    asserted bounds are Mosaic's pass mark and bounds near the figures (the
    best-eps median at 1.5x the measured one, as before; 1 - cosine, the
    round-off at eps = 0.1, no eps reaching 1e-5); the float32 gradient itself
    is checked against float64 below.
    """
    res = mosaic32
    assert res.dtype == "float32" and res.fd.shape == (6, 20)
    assert res.passed()  # Mosaic's marks: cosine >= 0.99, median <= 1e-3
    assert 1 - res.best_cosine <= 1e-8, res.table()  # README: 2.3e-9
    assert res.best_median_rel_error <= 1.5e-4, res.table()  # README: 6.2e-5; measured here 9.6e-5
    assert res.best_epsilon == 1.0
    eps = list(gc.MOSAIC_EPSILONS)
    assert 1.5e-4 <= res.median_rel_error[eps.index(0.1)] <= 7.5e-4, res.table()  # README: round-off 3.7e-4 at 0.1
    assert np.min(res.median_rel_error) > 1e-5, res.table()  # README: no eps of the sweep reaches 1e-5 in float32


@pytest.mark.x64
@pytest.mark.slow
def test_mosaic_check_float64(mosaic64):
    """float64: the goal (median <= 1e-5, cosine >= 0.999999) is met; measured 1.5e-10 at eps = 1e-3."""
    res = mosaic64
    assert res.dtype == "float64"
    assert res.passed(min_cosine=0.999999, max_rel_error=1e-5)
    assert res.best_median_rel_error <= 1e-8, res.table()
    # the U-curve: truncation O(h^2) for large steps
    assert res.median_rel_error[1] > 50 * res.median_rel_error[2] > 50**2 * res.median_rel_error[3]


@pytest.mark.x64
@pytest.mark.slow
def test_mosaic_float32_gradient_matches_float64(mosaic32, mosaic64):
    """The same point and directions: the float32 reverse-mode derivatives agree with float64 to ~4e-6."""
    a32, a64 = mosaic32.ad, mosaic64.ad
    rel = np.abs(a32 - a64) / np.abs(a64)
    assert np.median(rel) < 1e-5 and rel.max() < 1e-4, rel  # README: a median 3.7e-6
    assert mosaic32.value == pytest.approx(mosaic64.value, rel=2e-5)
