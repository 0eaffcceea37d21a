"""The host-side driver: output as it goes, and a clear stop when a run blows up."""


import numpy as np
import pytest

import jvortex as jv
from jvortex.app.cases import get_case
from jvortex.app.io import RunWriter, load
from jvortex.app.runner import SimulationError, output_spec, run_setup


def _lamb_oseen(n=32, **over):
    case = get_case("lamb-oseen")
    return case, case.setup(case.params({"n": n, **over}))


def test_run_writes_every_chunk(tmp_path):
    case, s = _lamb_oseen()
    path = tmp_path / "lo.h5"
    with RunWriter(str(path), s.config.grid, output_spec(s), {"case": case.name}) as w:
        state, hist = run_setup(s, w, progress=False)
    data = load(str(path))
    n_saves = s.n_steps // s.save_every
    assert data["omega"].shape == (n_saves,) + s.config.omega_shape
    np.testing.assert_allclose(data["t"][-1], float(state.t), rtol=1e-6)
    assert set(jv.DIAGNOSTICS) <= set(data["diagnostics"])
    np.testing.assert_allclose(data["diagnostics"]["circulation"], hist["circulation"])


def test_blow_up_stops_with_step_time_and_cfl_and_keeps_output(tmp_path):
    case, s = _lamb_oseen(64, nu=0.05, remesh="scatter")
    # 8x the explicit diffusion limit on the unbounded grid: the checkerboard mode grows ~50x per step
    lim = jv.dt_limits(s.config, s.state.omega, float(s.params.nu))["diffusion"]
    s.params = jv.make_params(float(s.params.nu), 8 * lim)
    s.n_steps, s.save_every = 50, 1
    path = tmp_path / "blow.h5"
    with pytest.raises(SimulationError, match=r"at step \d+ \(t = .*Lagrangian CFL number .* is [0-9.e+]+ \(limit 10\).*diffusion number"):
        with RunWriter(str(path), s.config.grid, output_spec(s), {"case": case.name}) as w:
            run_setup(s, w, progress=False)
    data = load(str(path))
    assert data["omega"].shape[0] >= 1, "completed chunks must be kept"
    assert np.all(np.isfinite(data["omega"]))


def test_stencil_overflow_stops_the_run():
    case = get_case("taylor-green")
    s = case.setup(case.params({"n": 32, "dt": 2.0, "max_shift": 1}))  # |u| dt / h ~ 10 cells
    with pytest.raises(SimulationError, match="max_shift"):
        run_setup(s, progress=False)


def test_writer_refuses_to_overwrite(tmp_path):
    p = tmp_path / "x.h5"
    p.write_bytes(b"")
    with pytest.raises(ValueError, match="exists"):
        RunWriter(str(p), jv.Grid((8, 8), 0.0, 1.0), {}, {}, force=False)
