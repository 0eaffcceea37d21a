"""Force post-processing: vortical-impulse force, coefficients, Strouhal number."""

import numpy as np
import pytest

import jvortex as jv


def test_impulse_force_is_minus_the_derivative():
    t = np.linspace(0, 2, 201)
    impulse = np.stack([np.sin(t), t**2], axis=1)
    tm, f = jv.impulse_force(t, impulse)
    np.testing.assert_allclose(tm, 0.5 * (t[1:] + t[:-1]))
    np.testing.assert_allclose(f[:, 0], -np.cos(tm), atol=1e-4)
    np.testing.assert_allclose(f[:, 1], -2 * tm, atol=1e-10)
    with pytest.raises(ValueError, match="impulse.shape"):
        jv.impulse_force(t, impulse[:5])


def test_force_coefficients():
    c = jv.force_coefficients(np.array([[1.0, -0.5]]), u_ref=2.0, length=0.5)
    np.testing.assert_allclose(c, [[1.0, -0.5]])  # F / (0.5 * 4 * 0.5)
    with pytest.raises(ValueError, match="u_ref"):
        jv.force_coefficients(np.ones(2), 0.0, 1.0)


def test_strouhal_recovers_frequency():
    t = np.linspace(0, 100, 20001)
    lift = 0.3 * np.sin(2 * np.pi * 0.165 * t + 0.4) + 0.01
    assert jv.strouhal(t, lift, 1.0, 1.0) == pytest.approx(0.165, rel=1e-3)
    assert jv.strouhal(t, lift, 2.0, 1.0, t_min=50) == pytest.approx(0.33, rel=1e-3)
    assert np.isnan(jv.strouhal(t[:100], lift[:100], 1.0, 1.0))


def test_morison_fit_recovers_coefficients():
    from jvortex.app.cases.oscillating_cylinder import morison_fit

    A, f = 0.8, 0.2
    t = np.linspace(0, 20, 4001)
    w = 2 * np.pi * f
    U, dU = A * w * np.cos(w * t), -A * w**2 * np.sin(w * t)
    force = -0.5 * 2.1 * np.abs(U) * U - (np.pi / 4) * 1.4 * dU
    cd, ca = morison_fit(t, force, A, f, t_min=5.0)
    assert cd == pytest.approx(2.1, rel=1e-9)
    assert ca == pytest.approx(1.4, rel=1e-9)
