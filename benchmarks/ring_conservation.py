"""Total vorticity and linear impulse of an inviscid Gaussian ring over 500 steps, per free-space reprojection.

    python benchmarks/ring_conservation.py [STEPS] [box|spectral ...]

The issue's conservation check of the vortex ring (float64, inviscid, 500 steps): the ring of
``jvortex.app.cases.vortex_ring`` (R = 1, Gamma = 1) with a/R = 0.2, a/h = 2, in a free-space box 4 cores + 0.2
wide around it and its travel, the default 3-D step (dimension-split, M4', classical stretching,
``poisson_sigma = 1``), nu = 1e-12, dt = 0.01, ``Config(reprojection=...)`` each way. Prints and writes
``ring-conservation.json`` in the working directory: every 50 steps the node sum of the vorticity over
max|omega| x the box's volume, the impulse's change relative to its start, the largest vorticity on the box's
faces over the initial peak, and the peak. ``docs/figures/ring-conservation.json`` holds the run of 2026-12-18
(README, "3-D").
"""

import json
import math
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from jvortex import solver  # noqa: E402
from jvortex.app.cases.vortex_ring import RADIUS, ring_vorticity  # noqa: E402
from jvortex.core import diagnostics  # noqa: E402
from jvortex.core.grid import Grid  # noqa: E402

CORE, H_PER_CORE, DT = 0.2, 2.0, 0.01


def box(n_steps: int) -> Grid:
    """The ring's box: 4 cores + 0.2 beyond the core on every side, and 0.3 per unit time of travel above."""
    h = CORE / H_PER_CORE
    m = 4 * CORE + 0.2
    lo = (-(RADIUS + m), -(RADIUS + m), -m - 0.2)
    up = (RADIUS + m, RADIUS + m, m + 0.2 + 0.3 * n_steps * DT)
    n = tuple(int(math.ceil((u - low) / h)) for low, u in zip(lo, up))
    return Grid(n, lo, tuple(low + k * h for low, k in zip(lo, n)), "unbounded")


def run(reprojection: str, n_steps: int, every: int = 50) -> dict:
    grid = box(n_steps)
    config = solver.Config(grid, poisson_sigma=1.0, reprojection=reprojection)
    omega = jnp.asarray(ring_vorticity(grid, CORE), jnp.float64)
    t0 = time.perf_counter()
    _, traj = solver.simulate(config, solver.init_state(config, omega), solver.make_params(1e-12, DT, ndim=3),
                              n_steps, every, on_failure="flag")
    wall = time.perf_counter() - t0
    peak = float(jnp.abs(omega).max())
    volume = math.prod(grid.length)
    I0 = np.asarray(diagnostics.impulse(grid, omega))
    rows = []
    for k, w in enumerate(np.asarray(traj.omega)):
        faces = max(np.abs(np.take(w, [0, -1], axis=a)).max() for a in (1, 2, 3))
        rows.append({"step": (k + 1) * every,
                     "total_vorticity": float(np.abs(w.sum(axis=(1, 2, 3))).max() * grid.cell_volume / (peak * volume)),
                     "impulse_change": float(np.abs(np.asarray(diagnostics.impulse(grid, jnp.asarray(w))) - I0).max()
                                             / np.abs(I0).max()),
                     "faces": float(faces / peak), "peak": float(np.abs(w).max() / peak)})
        print(reprojection, rows[-1], flush=True)
    return {"reprojection": reprojection, "grid": list(grid.shape), "wall_s": wall, "rows": rows}


def main(n_steps: int, forms):
    out = {"steps": n_steps, "core": CORE, "h_per_core": H_PER_CORE, "dt": DT, "float": "float64",
           "runs": [run(f, n_steps) for f in forms]}
    with open("ring-conservation.json", "w") as f:
        json.dump(out, f, indent=1)


if __name__ == "__main__":
    args = sys.argv[1:]
    steps = int(args.pop(0)) if args and args[0].isdigit() else 500
    main(steps, args or ["box", "spectral"])
