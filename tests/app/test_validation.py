"""The quick variants of the validation cases (``jvortex validate CASE --quick``), and the README's float32 figures.

The cheap ones run by default; the others are marked slow (``pytest -m slow``)
and are also what ``jvortex validate CASE --quick`` runs. The validations run
in the precision their cases choose (float32 unless a case switches x64 on, as
conservation, convergence and ellipse-perimeter do).
"""

import numpy as np
import pytest

from jvortex import solver
from jvortex.app.cases import conservation, get_case

# README figures of the quick runs ("What decides the cylinder's drag", float32: D/32, two updates, "6.4 % (quick
# case)"; measured now 5.95 %, the table notes its figures mostly predate the float32 fix of the mask's tail):
# check name -> upper bound near the figure
QUICK_FIGURES = {"cylinder-impulsive": {"Re 550, D/h = 32: mean |C_D - KL95|/KL95 over 1 <= T <= 6": 0.07}}


def _check(name, tmp_path):
    v = get_case(name).validate(quick=True, outdir=str(tmp_path))
    failed = [(c.name, c.value, c.tolerance) for c in v.checks if not c.passed]
    assert v.checks and not failed, failed
    assert (tmp_path / f"{name}.png").exists()
    values = {c.name: c.value for c in v.checks}
    for check, bound in QUICK_FIGURES.get(name, {}).items():
        assert values[check] <= bound, (check, values[check], bound)


@pytest.mark.parametrize("name", ["taylor-green", "lamb-oseen", "conservation", "ellipse-perimeter",
                                  "cylinder-impulsive", "cylinder-wake", "settling-disk", "dkt",
                                  "free-disk-shear", "stokes-array", "faxen-channel", "taylor-green-3d",
                                  "abc-flow", "vortex-ring"])
def test_quick_validation(name, tmp_path):
    _check(name, tmp_path)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["convergence", "transport", "decaying-turbulence", "cylinder-steady"])
def test_quick_validation_slow(name, tmp_path):
    _check(name, tmp_path)


# ----------------------------------------------------------------------------- the README's float32 figures


def test_conservation_drift_in_float32():
    """README ("Using it"): over the 1,000 steps of the conservation case, circulation and impulse drift by 5e-7 and
    5e-6 (relative) in float32 (measured: 4.7e-7 and 5.4e-6). The case's validation runs in float64 (6e-15, 4e-16);
    here its two flows run in float32, the package default, with bounds at about twice the figures."""
    drift = {}
    for flow, nu, dt in (("vortex", 1e-3, 0.01), ("pair", 1e-8, 0.001)):
        s = conservation.setup(conservation.CASE.params({"flow": flow, "steps": conservation.N_STEPS, "nu": nu,
                                                         "dt": dt}))
        assert s.state.omega.dtype == np.float32 and s.n_steps == 1000
        _, traj = solver.simulate(s.config, s.state, s.params, s.n_steps, s.save_every, save_fields=False)
        X, Y = s.config.grid.mesh()
        w0, v = np.asarray(s.state.omega, float), s.config.grid.cell_volume
        if flow == "vortex":
            g0 = np.sum(w0) * v
            drift[flow] = np.max(np.abs(np.asarray(traj.diagnostics["circulation"], float) - g0)) / abs(g0)
        else:
            i0 = np.array([np.sum(Y * w0), -np.sum(X * w0)]) * v
            imp = np.asarray(traj.diagnostics["impulse"], float)
            drift[flow] = np.max(np.linalg.norm(imp - i0, axis=1)) / np.linalg.norm(i0)
    assert drift["vortex"] < 1e-6, drift  # circulation: README 5e-7
    assert drift["pair"] < 1e-5, drift  # impulse: README 5e-6


@pytest.mark.slow  # the full validations (17 s); their quick variants run by default
def test_taylor_green_and_lamb_oseen_readme_figures(tmp_path):
    """README, table of validations (float32): taylor-green at 64^2, rel. L2 error 4.3e-3 (nu = 0.01) and 2.3e-3
    (nu = 0.05); lamb-oseen at 128^2, velocity 1.2e-4 and vorticity 1.1e-3 (measured: 4.25e-3, 2.31e-3, 1.18e-4,
    1.14e-3). The full validations, with bounds near the figures (their own tolerances are 1e-2, 1e-3 and 1e-2)."""
    tg = {c.name: c.value for c in get_case("taylor-green").validate(quick=False, outdir=str(tmp_path)).checks}
    assert tg["rel. L2 vorticity error at t=1, nu=0.01"] < 5e-3, tg
    assert tg["rel. L2 vorticity error at t=1, nu=0.05"] < 3e-3, tg
    lo = {c.name: c.value for c in get_case("lamb-oseen").validate(quick=False, outdir=str(tmp_path)).checks}
    assert lo["velocity from vorticity, rel. L2 error"] < 1.5e-4, lo
    assert lo["vorticity at t=1, rel. L2 error"] < 1.5e-3, lo
