"""Benchmark helpers that must agree with the solver (the benchmarks themselves run through ``jvortex bench``)."""

import jax.numpy as jnp
import pytest

from jvortex import solver
from jvortex.app import bench
from jvortex.core.grid import Grid


@pytest.mark.parametrize("shape, reprojection", [((12, 10, 8), "box"), ((12, 10, 8), "spectral"), ((16, 12), "box")])
def test_memory_bench_constant_shapes_are_the_solver_constants(shape, reprojection):
    """The compile-only memory bench stands in shapes for the free-space constants: they are the real ones (the
    spectral reprojection's Green's function among them; the box reprojection has none)."""
    upper = [-1.0 + 2.0 * n / shape[0] for n in shape]
    cfg = solver.Config(Grid(shape, -1.0, upper, "unbounded"), reprojection=reprojection)
    real = solver.constants(cfg, jnp.float32)
    fake = bench._constant_shapes(cfg, jnp.float32)
    assert sorted(real) == sorted(fake)
    for k in real:
        assert (tuple(real[k].shape), real[k].dtype) == (fake[k].shape, fake[k].dtype), k
    assert ("potential" in real) == (len(shape) == 3 and reprojection == "spectral")
    assert bench._constant_shapes(solver.Config(Grid(shape, -1.0, upper)), jnp.float32) == {}


@pytest.mark.slow  # a compile of a 3-D rollout's gradient (20 s) for a benchmark's own code
def test_rollout_memory_row_runs_and_differentiates():
    """The memory bench's checkpointed-rollout row (8^3, 3 steps): buffers from XLA, a finite gradient that the
    viscosity lowers the final energy, wall times of both programs."""
    row = bench._rollout_memory_row(8, 3, 1, True)
    assert row["gradient"]["total_mib"] > row["forward"]["total_mib"] > 0
    d_nu, d_amp = row["grad"]
    assert d_nu < 0 < d_amp  # more viscosity, less energy; a larger amplitude, more
    assert row["gradient_s"] > 0 and row["forward_s"] > 0


def test_equal_error_wall_interpolates_bounds_and_lower_bounds():
    """jax-cfd's wall at jvortex's error: log-log inside its (error, wall) frontier; its cheapest run at least as
    accurate above it ("bound"); its costliest run below it ("lower bound": no run got there); nothing without a
    finite error."""
    curve = [(0.1, 10.0), (0.05, 40.0), (0.08, 360.0), (float("nan"), 3.0)]  # the 0.08 run is off the frontier
    wall, basis = bench._equal_error_wall(curve, 0.05 * 2**0.5)
    assert basis == "interpolated" and abs(wall - 20.0) < 1e-9  # halfway in log error: the log-midpoint wall
    assert bench._equal_error_wall(curve, 0.2) == (10.0, "bound")
    assert bench._equal_error_wall(curve, 0.01) == (360.0, "lower bound")
    assert bench._equal_error_wall([(float("nan"), 1.0)], 0.01) == (None, None)
