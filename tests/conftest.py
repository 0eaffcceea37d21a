"""Shared test setup: float64 everywhere, small hypothesis budgets."""

import jax

jax.config.update("jax_enable_x64", True)

import os  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hypothesis import settings  # noqa: E402

# JAX compiles on first call, so per-example timing is meaningless: no deadline.
settings.register_profile("jvortex", deadline=None, max_examples=25, derandomize=True, database=None)
settings.load_profile("jvortex")


#: the repository root (examples, notebooks and docs live there)
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


def smooth_periodic_field(grid, rng, kmax=3, scale=1.0):
    """A random band-limited (|k| <= kmax per axis) real field on a periodic 2-D/3-D grid."""
    mesh = grid.mesh()
    L = grid.length
    out = np.zeros(grid.shape)
    for _ in range(6):
        ks = rng.integers(-kmax, kmax + 1, size=grid.ndim)
        phase = sum(2 * np.pi * k * x / l for k, x, l in zip(ks, mesh, L))
        out += scale * rng.standard_normal() * np.cos(phase + rng.uniform(0, 2 * np.pi))
    return out


def execute_notebook(path, cwd):
    """Run the notebook at ``path`` top to bottom (nbclient, working directory ``cwd``).

    Returns the executed notebook; fails the test if any cell raised.
    """
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    nb = nbformat.read(path, as_version=4)
    nbclient.NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": cwd}}).execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if o.output_type == "error"]
    assert not errors
    return nb
