"""Checks that can fail: each physics check of a quick validation passes as the solver is, and fails
when the physics is broken on purpose.

* Taylor-Green carried by a uniform stream and the Lamb-Oseen vortex pair: the transport's velocity
  zeroed or reversed (:func:`broken_velocity`), and the induced velocity alone zeroed or reversed.
* The quick settling disc and drafting-kissing-tumbling pair, whose figures are held to bands around the
  full runs': the coupling broken (:func:`broken_coupling`): the fluid's force on the bodies halved, the
  discs 2 % too dense, gravity doubled, or the bodies ignoring the flow.

The breaking mechanisms patch names in :mod:`jvortex.solver.stages` (the transport's Runge-Kutta
driver, the free-body update) and :mod:`jvortex.solver.config` (the velocity solver the operators are
built with), and clear the caches that hold operators and compiled runs built from them, before and
after; they are kept in the helpers below so that a change in how the step is composed only touches
them. (A user swaps a stage through ``Config(stages=...)``; the validations build their own configs,
so here the defaults are patched.)
"""

import contextlib
import json

import pytest

import jvortex.app.runner as runner
import jvortex.solver.config as config_module
import jvortex.solver.simulation as simulate_module
import jvortex.solver.stages as stages
from jvortex.app.cases import get_case, lamb_oseen, taylor_green
from jvortex.app.cli import main
from jvortex.app.runner import SimulationError
from jvortex.core import split as split_module
from jvortex.core.poisson import VelocitySolver


def _clear_caches():
    """Forget every operator and compiled step built so far (they may hold the patched functions)."""
    config_module.operators.cache_clear()
    simulate_module._jitted_simulate.cache_clear()
    runner._chunk_fn_cached.cache_clear()


def _patched(module, name, replacement):
    return _patched_many([(module, name, replacement)])


@contextlib.contextmanager
def _patched_many(replacements):
    with pytest.MonkeyPatch.context() as mp:
        for module, name, replacement in replacements:
            mp.setattr(module, name, replacement)
        _clear_caches()
        try:
            yield
        finally:
            _clear_caches()
    _clear_caches()


def broken_velocity(factor, part="transport"):
    """Run the solver with a velocity multiplied by ``factor`` (0: zeroed, -1: reversed).

    ``part="transport"``: the velocity the particles are moved with (induced velocity plus
    :math:`U_\\infty`), at every Runge-Kutta stage: it wraps the ``rates`` and ``first_rates`` that the
    transport stage passes to ``jvortex.solver.stages.rk_transport``, and the velocity of every sub-step of the
    dimension-split transport (``jvortex.core.split.advect``). ``part="induced"``: only the velocity
    solver's output (the :class:`~jvortex.core.poisson.VelocitySolver` that ``jvortex.solver.config``
    builds the operators with), so a free stream still carries the particles.
    """
    if part == "transport":
        original = stages.rk_transport

        def scale(k):
            u, s = k
            return factor * u, s

        def rk_transport(rates, omega0, dt, scheme, first_rates):
            return original(lambda disp, q: scale(rates(disp, q)), omega0, dt, scheme, scale(first_rates))

        original_advect = split_module.advect

        def advect(rm, grid, q, u, steps, midpoint=True):  # the dimension-split transport (3-D default)
            return original_advect(rm, grid, q, factor * u, steps, midpoint)

        return _patched_many([(stages, "rk_transport", rk_transport), (split_module, "advect", advect)])
    if part == "induced":
        original = config_module.make_velocity_solver

        class Scaled(VelocitySolver):
            def transform(self, wh):
                return factor * super().transform(wh)

            def __call__(self, omega, green=None):
                u = super().__call__(omega, green)
                return u if self.periodic else factor * u  # periodic: already scaled through transform

        def make_velocity_solver(*args, **kwargs):
            v = original(*args, **kwargs)
            return Scaled(v.grid, v.order, v.sigma)

        return _patched(config_module, "make_velocity_solver", make_velocity_solver)
    raise ValueError(f"part={part!r}: expected 'transport' or 'induced'")


# -- transport: Taylor-Green in a stream, the Lamb-Oseen vortex pair ---------------------------------
# (the checks that jvortex validate runs, at the quick validations' sizes)

def _translated_taylor_green():
    check, _, _ = taylor_green.decay_check(32, 0.01, taylor_green.U_INF)
    return check


def _vortex_pair():
    check, _, _ = lamb_oseen.pair_check(64)
    return check


def test_translated_taylor_green_passes():
    check = _translated_taylor_green()
    assert check.passed, (check.name, check.value)


@pytest.mark.parametrize("factor", [0.0, -1.0], ids=["zeroed", "reversed"])
def test_translated_taylor_green_fails_without_transport(factor):
    with broken_velocity(factor, "transport"):
        check = _translated_taylor_green()
    # the vortex moves by (1, 0.5): left in place, the error is about 1; moved backwards, more
    assert not check.passed and check.value > 0.5, (check.name, check.value)


def test_vortex_pair_passes():
    check = _vortex_pair()
    assert check.passed, (check.name, check.value)


@pytest.mark.parametrize("part", ["transport", "induced"])
@pytest.mark.parametrize("factor", [0.0, -1.0], ids=["zeroed", "reversed"])
def test_vortex_pair_fails_with_broken_velocity(factor, part):
    with broken_velocity(factor, part):
        check = _vortex_pair()
    # the centroid's displacement over the point-vortex one follows the factor: 0 in place, -1 backwards
    assert not check.passed and abs(check.value - factor) < 0.05, (check.name, check.value)


def broken_coupling(kind):
    """Run free bodies with their coupling broken: ``jvortex.solver.stages.update_velocity``, which turns the
    projected flow velocity, gravity and the collision forces into a body's new velocity, is wrapped.

    ``"ignore-flow"``: the projection is replaced by the body's own velocity (as if the projection weight
    were zero), so the body feels gravity, buoyancy and collisions but no fluid force. ``"half-force"``: the
    projection moved half-way back to the body's velocity, which halves the fluid's force. ``"gravity-x2"``:
    gravity doubled. ``"density+2%"``: the body 2 % denser than its parameter.
    """
    original = stages.update_velocity

    def update_velocity(V, Omega, V_proj, Omega_proj, density, gravity, dt, accel=None, ang_accel=None, *ratios):
        if kind == "ignore-flow":
            V_proj, Omega_proj = V, Omega
        elif kind == "half-force":
            V_proj, Omega_proj = (V + V_proj) / 2, (Omega + Omega_proj) / 2
        elif kind == "gravity-x2":
            gravity = 2 * gravity
        elif kind == "density+2%":
            density = 1.02 * density
        else:
            raise ValueError(f"kind={kind!r}: expected 'ignore-flow', 'half-force', 'gravity-x2' or 'density+2%'")
        return original(V, Omega, V_proj, Omega_proj, density, gravity, dt, accel, ang_accel, *ratios)

    return _patched(stages, "update_velocity", update_velocity)


# -- coupling: the quick settling disc and the drafting-kissing-tumbling pair ---------------------------
# (that the quick validations pass as the solver is is tests/app/test_validation.py::test_quick_validation)

@pytest.mark.parametrize("kind", ["half-force", pytest.param("density+2%", marks=pytest.mark.slow),
                                  pytest.param("gravity-x2", marks=pytest.mark.slow)])
def test_settling_disk_quick_fails_with_broken_coupling(kind, tmp_path):
    with broken_coupling(kind):
        v = get_case("settling-disk").validate(quick=True, outdir=str(tmp_path))
    # both figures leave their bands: the speed (2 %) and the distance fallen (3 %)
    failed = [c.name for c in v.checks if not c.passed]
    assert len(failed) == 2 and all("quick" in n for n in failed), [(c.name, c.value) for c in v.checks]


@pytest.mark.parametrize("kind", [pytest.param("half-force", marks=pytest.mark.slow),
                                  pytest.param("gravity-x2", marks=pytest.mark.slow)])
def test_dkt_quick_fails_with_broken_coupling(kind, tmp_path):  # slow: the settling disc's half-force runs by default
    with broken_coupling(kind):
        v = get_case("dkt").validate(quick=True, outdir=str(tmp_path))
    # the approach comes too early and the trailing disc falls too fast
    failed = [c.name for c in v.checks if not c.passed]
    assert any("approach" in n for n in failed) and any("fall speed" in n for n in failed), \
        [(c.name, c.value) for c in v.checks]


@pytest.mark.slow
def test_dkt_quick_approach_time_catches_a_denser_disc(tmp_path):
    """A 2 % error in the discs' density moves the approach out of its 0.005 s band."""
    with broken_coupling("density+2%"):
        v = get_case("dkt").validate(quick=True, outdir=str(tmp_path))
    failed = [c.name for c in v.checks if not c.passed]
    assert any("approach" in n for n in failed), [(c.name, c.value) for c in v.checks]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["settling-disk", "dkt"])
def test_quick_run_aborts_when_the_bodies_ignore_the_flow(name, tmp_path):
    """Without the fluid's force the discs fall freely until they outrun the remesher: the run raises."""
    with broken_coupling("ignore-flow"), pytest.raises(SimulationError, match="max_shift"):
        get_case(name).validate(quick=True, outdir=str(tmp_path))


def test_validate_exits_1_when_a_check_fails(tmp_path, capsys):
    """``jvortex validate`` exits 1 when a check fails: the quick Taylor-Green with the transport zeroed fails
    the translated run's check, and only it (the vortex at rest is steady: those still pass)."""
    with broken_velocity(0.0, "transport"):
        rc = main(["validate", "taylor-green", "--quick", "--json", "--outdir", str(tmp_path)])
    res = json.loads(capsys.readouterr().out)
    failed = [c["name"] for c in res["checks"] if not c["passed"]]
    assert rc == 1 and not res["passed"] and len(res["checks"]) == 3, res
    assert len(failed) == 1 and "U_inf" in failed[0], failed


# -- 3-D: the quick Taylor-Green vortex at Re 1600 -------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("factor", [0.0, -1.0])
def test_taylor_green_3d_quick_fails_with_broken_transport(factor, tmp_path):
    """The laminar phase's dissipation nu<|omega|^2> leaves its 2 % band when the particles are not moved
    (or moved backwards): the vortex sheets that raise it are made by the transport."""
    with broken_velocity(factor, "transport"):
        v = get_case("taylor-green-3d").validate(quick=True, outdir=str(tmp_path))
    assert not v.checks[0].passed, (v.checks[0].name, v.checks[0].value)


# -- 3-D: the quick ABC flow -------------------------------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("factor", [0.0, -1.0])
def test_abc_flow_quick_fails_with_broken_transport(factor, tmp_path):
    """The ABC flow carried by the stream leaves its tolerance when the particles are not moved or moved backwards;
    at rest it fails too (its advection and stretching must cancel), so both decay checks fail."""
    with broken_velocity(factor, "transport"):
        v = get_case("abc-flow").validate(quick=True, outdir=str(tmp_path))
    failed = [c.name for c in v.checks if not c.passed]
    assert any("carried" in n for n in failed), [(c.name, c.value) for c in v.checks]


@pytest.mark.slow
@pytest.mark.parametrize("factor", [0.0, 0.5])
def test_vortex_ring_quick_fails_with_a_wrong_velocity(factor, tmp_path):
    """The ring's speed leaves its 3 % band when the particles are not moved or moved at half the velocity."""
    with broken_velocity(factor, "transport"):
        v = get_case("vortex-ring").validate(quick=True, outdir=str(tmp_path))
    assert not v.checks[0].passed, (v.checks[0].name, v.checks[0].value)
