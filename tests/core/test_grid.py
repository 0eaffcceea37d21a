"""Grid: normalisation, hashing, derived quantities, validation."""

import math

import numpy as np
import pytest

import jvortex as jv


def test_equal_and_hashable():
    a = jv.Grid((16, 32), (0, 0), (1, 2), "periodic")
    b = jv.Grid([16, 32], [0.0, 0.0], [1.0, 2.0], ["periodic", "periodic"])
    c = jv.Grid((16, 32), 0, (1, 2))
    assert a == b == c
    assert hash(a) == hash(b) == hash(c)
    assert len({a, b, c}) == 1
    assert a != jv.Grid((16, 32), (0, 0), (1, 2), "unbounded")
    assert a != jv.Grid((16, 32), (0.5, 0), (1.5, 2))
    assert {a: 1}[b] == 1


def test_frozen():
    g = jv.Grid((16, 16))
    with pytest.raises(AttributeError):
        g.shape = (8, 8)


def test_normalised_fields():
    g = jv.Grid(np.array([8, 8, 8]), 0, 1, "unbounded")
    assert g.shape == (8, 8, 8) and all(type(n) is int for n in g.shape)
    assert g.lower == (0.0, 0.0, 0.0) and all(type(v) is float for v in g.lower + g.upper)
    assert g.boundary == ("unbounded",) * 3
    assert g.ndim == 3


def test_defaults_are_2pi_periodic():
    g = jv.Grid((16, 16))
    assert g.lower == (0.0, 0.0)
    assert g.upper == (2 * math.pi, 2 * math.pi)
    assert g.boundary == ("periodic", "periodic")
    assert g.all_periodic and not g.all_unbounded


def test_spacing_and_derived():
    g = jv.Grid((16, 32), (-1.0, 0.0), (1.0, 4.0), ("periodic", "unbounded"))
    assert g.spacing == (0.125, 0.125)
    assert g.h == 0.125
    assert g.cell_volume == 0.125**2
    assert g.size == 16 * 32
    assert g.length == (2.0, 4.0)
    assert g.periodic == (True, False)
    assert not g.all_periodic and not g.all_unbounded


def test_axes_and_mesh():
    g = jv.Grid((4, 8), (-1.0, 2.0), (1.0, 6.0))
    ax, ay = g.axes()
    np.testing.assert_array_equal(ax, [-1.0, -0.5, 0.0, 0.5])
    np.testing.assert_array_equal(ay, 2.0 + 0.5 * np.arange(8))
    x, y = g.mesh()
    assert x.shape == y.shape == (4, 8)
    assert x.dtype == np.float64
    np.testing.assert_array_equal(x[:, 3], ax)  # ij indexing: axis 0 is x
    np.testing.assert_array_equal(y[2, :], ay)
    assert np.all(x < g.upper[0]) and np.all(y < g.upper[1])  # upper is exclusive


def test_to_dict_roundtrip():
    g = jv.Grid((8, 8, 16), (0, 0, 0), (1, 1, 2), "unbounded")
    assert jv.Grid(**g.to_dict()) == g


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(shape=16), "shape"),
        (dict(shape=(16,)), "shape"),
        (dict(shape=(8, 8, 8, 8)), "shape"),
        (dict(shape=(3, 16)), "shape"),
        (dict(shape=(16, 16), lower=(0, 0, 0)), "lower"),
        (dict(shape=(16, 16), upper=(1,)), "upper"),
        (dict(shape=(16, 16), lower=1.0, upper=1.0), "upper > lower"),
        (dict(shape=(16, 16), lower=2.0, upper=1.0), "upper > lower"),
        (dict(shape=(16, 16), lower=0.0, upper=math.inf), "finite"),
        (dict(shape=(16, 16), lower=math.nan, upper=1.0), "finite"),
        (dict(shape=(16, 16), boundary="wall"), "boundary='wall'"),
        (dict(shape=(16, 16), boundary=("periodic",)), "boundary"),
        (dict(shape=(16, 16), lower=0.0, upper=(1.0, 2.0)), "spacing"),
    ],
)
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        jv.Grid(**kwargs)
