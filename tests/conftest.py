"""Shared test setup: float32 (the package default) unless a test is marked ``x64``; small hypothesis budgets.

The default suite runs in the precision users run: ``jax_enable_x64`` off, float32 tolerances. A test whose
check is below float32 round-off (gradients against finite differences, invariants to 1e-10, convergence
slopes) is marked ``@pytest.mark.x64`` (a module entirely in float64 sets ``pytestmark = pytest.mark.x64``);
the precision is set before the test's fixtures are built and restored after its teardown, so a
module-scoped fixture is built in the precision of the first test that uses it (keep such a module in one
precision). Inside a test, ``jvortex.app.cases.base.x64(enabled)`` switches for a block.
"""

import os

# The suite is mostly compiles of small programs: without LLVM's expensive passes XLA's CPU compiles of the 3-D
# steps are about a sixth shorter (measured 43 -> 36 s on two compile-bound tests) and the run-bound tests
# measured take as long (79.7 against 80.0 s); the floating-point semantics are the same (no fast-math either
# way), and a program recomputed under checkpointing still rounds as the stored one did (at LLVM's optimisation
# level 1, which is faster still, it did not: tests/solver/test_checkpoint.py). Set before JAX's backend
# starts; the CLI tests' subprocesses inherit it.
_TEST_XLA_FLAGS = "--xla_llvm_disable_expensive_passes=true"
if "xla_llvm_disable_expensive_passes" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + _TEST_XLA_FLAGS).strip()

import jax  # noqa: E402
import numpy as np
import pytest
from hypothesis import settings

# JAX compiles on first call, so per-example timing is meaningless: no deadline.
settings.register_profile("jvortex", deadline=None, max_examples=25, derandomize=True, database=None)
settings.load_profile("jvortex")


_X64_BEFORE = pytest.StashKey[bool]()


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):
    """Set the precision of ``item`` before any of its fixtures are set up."""
    item.stash[_X64_BEFORE] = bool(jax.config.jax_enable_x64)
    jax.config.update("jax_enable_x64", item.get_closest_marker("x64") is not None)


@pytest.hookimpl(trylast=True)
def pytest_runtest_teardown(item, nextitem):
    """Restore the precision that was on before ``item`` (after its fixtures' teardown)."""
    jax.config.update("jax_enable_x64", item.stash.get(_X64_BEFORE, False))


#: float32 machine epsilon (2**-23, about 1.19e-7): the float32 tolerances of the suite are multiples of it
EPS32 = float(np.finfo(np.float32).eps)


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


def check_notebook_statically(path):
    """What a notebook needs from the package, checked without running it (seconds, not a minute).

    Every code cell compiles (IPython magics and shell lines dropped), every import statement runs, and every
    attribute it reads from an imported jvortex module (``jv.make_simulate``, ``ens.make_ensemble``) exists.
    Running the notebooks top to bottom is ``pytest -m slow`` (tests/app/test_notebooks.py).
    """
    import ast
    import importlib

    nbformat = pytest.importorskip("nbformat")
    nb = nbformat.read(path, as_version=4)
    modules = {}
    for cell in nb.cells:
        if cell.cell_type != "code":
            continue
        src = "\n".join(line for line in cell.source.splitlines() if not line.lstrip().startswith(("%", "!")))
        tree = ast.parse(src, filename=path)
        compile(tree, path, "exec")
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for a in node.names:
                    mod = importlib.import_module(a.name)
                    modules[a.asname or a.name.split(".")[0]] = mod if a.asname else importlib.import_module(
                        a.name.split(".")[0])
            elif isinstance(node, ast.ImportFrom):
                mod = importlib.import_module(node.module)
                for a in node.names:
                    obj = getattr(mod, a.name, None)
                    if obj is None:
                        obj = importlib.import_module(f"{node.module}.{a.name}")
                    modules[a.asname or a.name] = obj
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name):
                owner = modules.get(node.value.id)
                if owner is not None and getattr(owner, "__name__", "").startswith("jvortex"):
                    assert hasattr(owner, node.attr), f"{os.path.basename(path)}: {node.value.id}.{node.attr} is gone"
    assert any(n.startswith("jv") or getattr(m, "__name__", "").startswith("jvortex") for n, m in modules.items())
