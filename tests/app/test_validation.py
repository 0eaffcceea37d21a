"""The quick variants of the validation cases (``jvortex validate CASE --quick``).

The cheap ones run by default; the others are marked slow (``pytest -m slow``)
and are also what ``jvortex validate CASE --quick`` runs.
"""

import pytest

from jvortex.app.cases import get_case


def _check(name, tmp_path):
    v = get_case(name).validate(quick=True, outdir=str(tmp_path))
    failed = [(c.name, c.value, c.tolerance) for c in v.checks if not c.passed]
    assert v.checks and not failed, failed
    assert (tmp_path / f"{name}.png").exists()


@pytest.mark.parametrize("name", ["taylor-green", "lamb-oseen", "conservation", "ellipse-perimeter",
                                  "cylinder-impulsive", "cylinder-steady", "cylinder-wake", "settling-disk", "dkt",
                                  "free-disk-shear"])
def test_quick_validation(name, tmp_path):
    _check(name, tmp_path)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["convergence", "transport", "decaying-turbulence"])
def test_quick_validation_slow(name, tmp_path):
    _check(name, tmp_path)
