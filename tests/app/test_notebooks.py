"""The notebooks: every one imports and names only what the package has (default suite); the cylinder,
sedimentation and ensemble notebooks run top to bottom and print sane results (``pytest -m slow``: about
2.5 minutes on 2 cores; the quick-start notebook runs in the default suite, tests/app/test_examples.py)."""

import glob
import math
import os
import re

import pytest
from conftest import (
    ROOT,  # noqa: E402
    check_notebook_statically,
    execute_notebook,
)

NOTEBOOKS = sorted(glob.glob(os.path.join(ROOT, "notebooks", "*.ipynb")))


@pytest.mark.parametrize("path", NOTEBOOKS, ids=os.path.basename)
def test_notebook_imports_and_names_exist(path):
    check_notebook_statically(path)


def test_a_stale_name_is_caught(tmp_path):
    """The static check fails on a notebook that reads a name the package does not have."""
    nbformat = pytest.importorskip("nbformat")
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_code_cell("%matplotlib inline\nimport jvortex as jv\njv.make_simulate\njv.simulate_old")]
    path = tmp_path / "stale.ipynb"
    nbformat.write(nb, str(path))
    with pytest.raises(AssertionError, match="jv.simulate_old is gone"):
        check_notebook_statically(str(path))


def _run(name):
    nb = execute_notebook(os.path.join(ROOT, "notebooks", name), ROOT)
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    n_figures = sum("image/png" in o.get("data", {}) for o in outputs)
    return text, n_figures


def _number(pattern, text):
    m = re.search(pattern, text)
    assert m, f"{pattern!r} not printed"
    value = float(m.group(1))
    assert math.isfinite(value), f"{pattern!r}: {value}"
    return value


@pytest.mark.slow
def test_cylinder_wake_notebook():
    text, n_figures = _run("cylinder_wake.ipynb")
    assert n_figures >= 2
    cd = _number(r"C_D \(momentum exchange, t = [^)]*\): ([-\d.eE+]+)", text)
    cd_imp = _number(r"C_D \(vortical impulse\): +([-\d.eE+]+)", text)
    assert 1.0 < cd < 3.0  # Re 40 after the impulsive start: between the steady 1.5 and the start's peak
    assert abs(cd_imp / cd - 1) < 0.01  # the two force measures (README: 0.02 % apart on the impulsive cylinder)
    ld = _number(r"recirculation length L/D: ([-\d.eE+]+)", text)
    assert 0.5 < ld < 3.0  # an attached pair of eddies exists and is still short of the steady 2.1-2.35
    st = _number(r"St +([-\d.eE+]+) +reference band", text)
    assert 0.12 < st < 0.22  # shedding has started at Re 100 (validated: 0.160-0.170)
    assert _number(r"C_L_amplitude +([-\d.eE+]+)", text) > 0.05


@pytest.mark.slow
def test_sedimentation_notebook():
    text, n_figures = _run("sedimentation.ipynb")
    assert n_figures >= 2
    re_max = _number(r"Re_max = U_max d / nu: ([-\d.eE+]+)", text)
    assert 5.0 < re_max < 25.0  # the disc falls (reference 17.3; d/h = 16 gives 14.5)
    x_end = _number(r"lateral position at the end: x = ([-\d.eE+]+)", text)
    assert abs(x_end - 1.0) < 1e-3  # a centred start stays on the centreline
    gap = _number(r"minimum gap over all steps: ([-\d.eE+]+) d", text)
    assert gap >= 0.0 and "no overlap" in text
    assert _number(r"falls up to ([-\d.eE+]+) cm/s faster", text) > 0  # drafting
    t_kiss = _number(r"kissing time \(gap < 2 collision ranges\): ([-\d.eE+naN]+) s", text)
    t_tumble = _number(r"tumbling time \(line of centres past 45 degrees\): ([-\d.eE+naN]+) s", text)
    assert 0.1 < t_kiss < t_tumble < 0.3  # d/h = 24: kiss 0.168 s, tumble 0.233 s


@pytest.mark.slow
def test_ensembles_notebook():
    text, n_figures = _run("ensembles.ipynb")
    assert n_figures >= 1
    cds = [float(v) for v in re.findall(r"mean C_D \(last 10 steps\) = ([-\d.eE+]+)", text)]
    assert len(cds) == 4 and all(math.isfinite(c) and 0.5 < c < 10.0 for c in cds)
    assert all(a > b for a, b in zip(cds, cds[1:]))  # the members are ordered by Reynolds number: drag falls
    scale = _number(r"max \|omega\| = ([-\d.eE+]+)", text)
    assert scale > 1.0
    assert _number(r"its own single run: max difference ([-\d.eE+]+)", text) < 1e-4 * scale
    assert _number(r"batch_size=2 against one vmap: +max difference ([-\d.eE+]+)", text) < 1e-5 * scale
    grads = [float(v) for v in re.findall(r"d C_D / d nu = +([-\d.eE+]+)", text)]
    assert len(grads) == 4 and all(math.isfinite(g) and g != 0 for g in grads)
    assert _number(r"central difference [-\d.eE+]+: relative difference ([-\d.eE+]+)", text) < 1e-2
