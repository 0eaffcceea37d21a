"""Bad input is rejected with a ValueError that names the argument and its value."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jvortex as jv

G = jv.Grid((16, 16), 0.0, 2 * math.pi)
G3 = jv.Grid((8, 8, 8), 0.0, 2 * math.pi)


@pytest.mark.parametrize("name", ["nu", "dt"])
@pytest.mark.parametrize("value,shown", [(0.0, "0.0"), (-1.0, "-1.0"), (math.nan, "nan"), (math.inf, "inf"),
                                         (-math.inf, "-inf")])
def test_make_params_rejects(name, value, shown):
    kwargs = dict(nu=0.01, dt=0.1)
    kwargs[name] = value
    with pytest.raises(ValueError, match=f"{name}={shown}"):
        jv.make_params(**kwargs)


def test_make_params_rejects_bad_entry_in_batch():
    with pytest.raises(ValueError, match="nu="):
        jv.make_params(np.array([0.1, 0.0, 0.2]), 0.1)


def test_make_params_u_inf():
    with pytest.raises(ValueError, match="u_inf"):
        jv.make_params(0.01, 0.1, (1.0, 2.0, 3.0, 4.0))
    with pytest.raises(ValueError, match="ndim=4"):
        jv.make_params(0.01, 0.1, ndim=4)
    with pytest.raises(ValueError, match="gravity"):
        jv.make_params(0.01, 0.1, (1.0, 2.0, 3.0), gravity=(0.0, -1.0))
    with pytest.raises(ValueError, match="u_inf"):
        jv.make_params(0.01, 0.1, (1.0, 2.0), ndim=3)
    with pytest.raises(ValueError, match="u_inf"):
        jv.make_params(0.01, 0.1, (1.0, math.nan))
    p = jv.make_params(0.01, 0.1, ndim=3)
    np.testing.assert_array_equal(p.u_inf, np.zeros(3))
    # the dimension from the free stream or the gravity, as a 3-D user writes it
    p = jv.make_params(0.01, 0.1, (1.0, 0.0, 0.0))
    assert p.u_inf.shape == (3,) and p.gravity.shape == (3,)
    assert jv.make_params(0.01, 0.1, gravity=(0.0, 0.0, -1.0)).u_inf.shape == (3,)
    # at rest, with neither: the dimension is the grid's, at the step
    bare = jv.make_params(0.01, 0.1)
    assert bare.u_inf is None and bare.gravity is None
    np.testing.assert_array_equal(jv.with_dimension(bare, 3).u_inf, np.zeros(3))


def test_a_3d_step_with_2d_params_says_how_to_build_them():
    g = jv.Grid((8, 8, 8), 0.0, 2 * math.pi)
    cfg = jv.Config(g)
    with pytest.raises(ValueError, match=r"make_params\(\.\.\., ndim=3\)"):
        jv.make_step(cfg)(jv.init_state(cfg, np.zeros((3, 8, 8, 8))), jv.make_params(0.01, 0.1, (1.0, 0.0)))


def test_make_params_without_a_free_stream_serves_2d_and_3d_steps():
    """``make_params(nu, dt)`` as a 2-D user writes it (and as every 2-D case does) drives a 3-D step, and equals
    the explicit zero free stream of that dimension."""
    bare = jv.make_params(0.05, 0.1)
    cfg = jv.Config(jv.Grid((8, 8, 8), 0.0, 2 * math.pi))
    w = jnp.asarray(np.random.default_rng(0).standard_normal((3, 8, 8, 8)), jnp.float32)
    st = jv.init_state(cfg, w)
    step = jv.make_step(cfg)
    a = jax.jit(step)(st, bare).omega
    b = jax.jit(step)(st, jv.make_params(0.05, 0.1, ndim=3)).omega
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert float(jnp.max(jnp.abs(a - w))) > 1e-3  # the step did something


def test_make_params_accepts_tracers():
    """Inside jit the values are not concrete: no check, no error."""
    out = jax.jit(lambda nu: jv.make_params(nu, 0.1).nu * 2)(0.5)
    assert float(out) == 1.0


@pytest.mark.parametrize("shape", [(16, 8), (2, 16, 16), (16,), (17, 16)])
def test_init_state_wrong_shape_2d(shape):
    cfg = jv.Config(G)
    with pytest.raises(ValueError, match=r"omega\.shape=" + repr(shape).replace("(", r"\(").replace(")", r"\)")):
        jv.init_state(cfg, np.zeros(shape))


def test_init_state_wrong_shape_3d():
    cfg = jv.Config(G3)
    with pytest.raises(ValueError, match="omega.shape"):
        jv.init_state(cfg, np.zeros((8, 8, 8)))
    with pytest.raises(ValueError, match="omega.shape"):
        jv.init_state(cfg, np.zeros((2, 8, 8, 8)))


@pytest.mark.parametrize("dtype", [np.int32, np.int64, np.bool_, np.complex128])
def test_init_state_rejects_non_float_dtype(dtype):
    cfg = jv.Config(G)
    with pytest.raises(ValueError, match="omega.dtype"):
        jv.init_state(cfg, np.zeros(G.shape, dtype))


def test_init_state_rejects_int_list():
    with pytest.raises(ValueError, match="omega.dtype"):
        jv.init_state(jv.Config(G), [[1] * 16] * 16)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_init_state_rejects_non_finite(bad):
    w = np.zeros(G.shape)
    w[3, 4] = bad
    with pytest.raises(ValueError, match="omega"):
        jv.init_state(jv.Config(G), w)
    with pytest.raises(ValueError, match="omega"):
        jv.init_state(jv.Config(G), jnp.asarray(w, jnp.float32))


def test_init_state_accepts_float32_and_lists():
    s = jv.init_state(jv.Config(G), np.zeros(G.shape, np.float32))
    assert s.omega.dtype == jnp.float32 and s.t.dtype == jnp.float32
    assert int(s.step) == 0 and not bool(s.overflow)
    s = jv.init_state(jv.Config(G), [[0.5] * 16] * 16, t=2.0)
    assert s.omega.dtype == jnp.result_type(float) and float(s.t) == 2.0  # a list: the default float (float32)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(kernel="m5"), "kernel='m5'"),
        (dict(scheme="rk3"), "scheme='rk3'"),
        (dict(remesh="splat"), "remesh='splat'"),
        (dict(max_shift=0), "max_shift=0"),
        (dict(max_shift=1.5), "max_shift=1.5"),
        (dict(dealias=1), "dealias=1"),
        (dict(reproject_every=-1), "reproject_every=-1"),
        (dict(reproject_every=1.5), "reproject_every=1.5"),
        (dict(reproject_every=True), "reproject_every=True"),
    ],
)
def test_config_rejects(kwargs, match):
    with pytest.raises(ValueError, match=match):
        jv.Config(G, **kwargs)


def test_config_rejects_non_grid():
    with pytest.raises(ValueError, match="grid="):
        jv.Config((16, 16))


@pytest.mark.parametrize("shape,kernel", [((4, 4), "lambda64"), ((8, 8), "lambda64"), ((4, 4), "m4p"),
                                          ((6, 6), "lambda42")])
def test_config_rejects_grid_too_small_for_kernel(shape, kernel):
    g = jv.Grid(shape, 0.0, 1.0)
    with pytest.raises(ValueError, match=r"grid\.shape=" + repr(shape).replace("(", r"\(").replace(")", r"\)")):
        jv.Config(g, kernel=kernel)


def test_config_accepts_aliases_and_is_hashable():
    a, b = jv.Config(G), jv.Config(G, kernel="m4p", scheme="rk2", remesh="stencil")
    assert a == b and hash(a) == hash(b)
    jv.Config(G, kernel="M4'")


def test_grid_rejects_unknown_boundary():
    with pytest.raises(ValueError, match="boundary='wall'"):
        jv.Grid((16, 16), 0.0, 1.0, ("periodic", "wall"))


def test_unknown_kernel():
    with pytest.raises(ValueError, match="kernel='gauss'"):
        jv.get_kernel("gauss")


@pytest.mark.parametrize("kwargs,match", [(dict(cfl=0.0), "cfl=0.0"), (dict(cfl=math.inf), "cfl=inf"),
                                          (dict(nu=-1.0), "nu=-1.0"), (dict(nu=math.nan), "nu=nan")])
def test_dt_limits_rejects(kwargs, match):
    x, y = G.mesh()
    args = dict(nu=0.1, cfl=0.5)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        jv.dt_limits(jv.Config(G), np.sin(x) * np.sin(y), **args)


def test_mixed_3d_spectral_reprojection_rejected_by_the_config():
    g = jv.Grid((16, 16, 16), 0.0, 1.0, ("periodic", "unbounded", "unbounded"))
    with pytest.raises(ValueError, match="reprojection='spectral'.*mixed periodic/unbounded"):
        jv.Config(g, reprojection="spectral")
    assert jv.Config(g).reproject_period == 1  # the default: every step, in the box
    import dataclasses  # a refused combination is refused through dataclasses.replace too

    spectral = jv.Config(jv.Grid((16, 16, 16), 0.0, 1.0, "unbounded"), reprojection="spectral")
    with pytest.raises(ValueError, match="reprojection='spectral'"):
        dataclasses.replace(spectral, grid=g)
    jv.Config(jv.Grid((16, 16), 0.0, 1.0, ("periodic", "unbounded")), reprojection="spectral")  # 2-D: no effect


def test_bad_poisson_sigma_named():
    g = jv.Grid((16, 16), -1.0, 1.0, "unbounded")
    with pytest.raises(ValueError, match="poisson_sigma=-1"):
        jv.Config(g, poisson_sigma=-1.0)


def test_make_params_refuses_a_body_of_another_dimension():
    """A disc in a 3-D flow (or a ball with a 2-D stream, or two bodies of different dimensions) is named with the
    flow's dimension and where it came from."""
    from jvortex.bodies.shapes import Ball, Circle

    disc = jv.Body(Circle(0.5), jv.Fixed((0.0, 0.0)))
    ball = jv.Body(Ball(0.5), jv.Fixed((0.0, 0.0, 0.0)))
    with pytest.raises(ValueError, match=r"bodies\[0\].shape=.* is 2-D but the flow is 3-D"):
        jv.make_params(0.01, 0.1, (1.0, 0.0, 0.0), bodies=(disc,))
    with pytest.raises(ValueError, match=r"bodies\[0\].shape=.* is 3-D but the flow is 2-D"):
        jv.make_params(0.01, 0.1, ndim=2, bodies=(ball,))
    with pytest.raises(ValueError, match=r"bodies\[1\].shape=.* is 2-D but the flow is 3-D"):
        jv.make_params(0.01, 0.1, bodies=(ball, disc))
    assert jv.make_params(0.01, 0.1, bodies=(ball,)).u_inf.shape == (3,)
