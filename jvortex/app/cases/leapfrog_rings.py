r"""Two coaxial vortex rings leapfrogging in free space (gallery, no reference).

Two equal Gaussian rings (radius :math:`R = 1`, circulation :math:`\Gamma = 1`, core ``core``, the profile of
:func:`jvortex.app.cases.vortex_ring.ring_vorticity`) on the :math:`z` axis, ``separation`` apart: the rear ring,
in the front one's induced velocity, shrinks and speeds up, the front one widens and slows, and the rear passes
through the front; then the roles swap (Dyson 1893; Shariff & Leonard 1992, Annu. Rev. Fluid Mech. 24,
235-279). ``jvortex run leapfrog-rings`` writes the run file and its picture (the |omega| isosurface and the
meridian plane); ``jvortex plot runs/leapfrog-rings.h5 --index K`` draws snapshot ``K``; :func:`draw_strip` a
row of snapshots (README gallery).

At the default sizes (cores :math:`a = 0.15`, separation 0.8: :math:`a/d \approx 0.19`, :math:`h = a/2`,
54 x 54 x 48 nodes, 432 steps to t = 12 in 72 s on 2 CPU cores) the rear ring passes through the front one
once (t ~ 2) and the two then merge into one ring (t ~ 6): thick cores. Repeated leapfrogging needs thinner
cores, so finer grids.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from jvortex import solver
from jvortex.app.cases.base import Case, Setup, steps_for
from jvortex.app.cases.vortex_ring import GAMMA, ring_vorticity
from jvortex.core.grid import Grid

DEFAULTS = {"core": 0.15, "h_per_core": 2.0, "separation": 0.8, "re": 1000.0, "t_end": 12.0, "n_saves": 48,
            "cfl": 0.4, "half_width": 2.0, "z_min": -1.2, "z_max": 2.4, "frame_speed": 0.4, "kernel": "m4p",
            "poisson_sigma": 1.0}


def setup(p) -> Setup:
    r"""The two rings at :math:`z = 0` and :math:`z = ` ``separation`` on the unbounded box
    :math:`[-w, w]^2\times[z_\text{min}, z_\text{max}]` (``half_width`` = w) with :math:`h` = ``core / h_per_core``,
    :math:`\mathrm{Re}_\Gamma` = ``re``; the step from the Lagrangian CFL ``cfl`` against the peak vorticity. The
    box moves with the pair at ``frame_speed`` (a free stream :math:`-` ``frame_speed`` along :math:`z`; the
    default 0.4 is about the pair's speed at the default sizes), so that a small box holds the rings."""
    if not (p["separation"] > 2 * p["core"]):
        raise ValueError(f"separation={p['separation']!r}: the rings overlap; it must exceed two cores "
                         f"(core={p['core']!r})")
    h = p["core"] / p["h_per_core"]
    w = p["half_width"]
    lo, up = (-w, -w, p["z_min"]), (w, w, p["z_max"])
    n = tuple(int(math.ceil((u - low) / h)) for low, u in zip(lo, up))
    grid = Grid(n, lo, tuple(low + k * h for low, k in zip(lo, n)), "unbounded")
    config = solver.Config(grid, kernel=p["kernel"], poisson_sigma=p["poisson_sigma"])
    lifted = Grid(n, (lo[0], lo[1], lo[2] - p["separation"]),
                  (grid.upper[0], grid.upper[1], grid.upper[2] - p["separation"]), "unbounded")
    omega = ring_vorticity(grid, p["core"]) + ring_vorticity(lifted, p["core"])
    dt_max = p["cfl"] * math.pi * p["core"] ** 2 / GAMMA
    n_steps, save_every, dt = steps_for(p["t_end"], dt_max, n_saves=p["n_saves"])
    return Setup(config, solver.init_state(config, jnp.asarray(omega, jnp.float32)),
                 solver.make_params(GAMMA / p["re"], dt, (0.0, 0.0, -p["frame_speed"])), n_steps, save_every)


def ring_centroids(grid: Grid, omega) -> np.ndarray:
    r"""The axial positions of the two rings' vorticity centroids, above and below the mid point of their
    :math:`\omega_\theta r^2`-weighted centre (a diagnostic of the leapfrogging: the order of the two swaps)."""
    x, y, z = grid.mesh()
    w = np.asarray(omega, np.float64)
    r = np.maximum(np.hypot(x, y), 1e-12)
    wt = (x * w[1] - y * w[0]) / r * r**2
    zc = np.sum(z * wt) / np.sum(wt)
    below, above = z < zc, z >= zc
    return np.array([np.sum((z * wt)[below]) / np.sum(wt[below]), np.sum((z * wt)[above]) / np.sum(wt[above])])


def draw_strip(path: str, out: str, times=(0.25, 2.0, 4.0, 6.0, 8.0, 10.0), level: float = 0.25) -> str:
    r"""Snapshots of the run file ``path`` (written by ``jvortex run leapfrog-rings``) at the saves nearest
    ``times``: the isosurfaces :math:`|\omega| = ` ``level`` :math:`\max|\omega|` coloured by height in the moving
    box (top row) and :math:`\omega_\theta` in the meridian plane :math:`y = 0` (bottom row: the two cores on
    each side orbit each other), written to ``out`` (PNG)."""
    from jvortex.app import io
    from jvortex.app.plotting import figure, isosurface, run_context, save

    first, s = run_context(path, 0)
    grid = s.config.grid
    t_saves = np.asarray(first["t"])
    picks = [int(np.argmin(np.abs(t_saves - t))) for t in times]
    n = len(picks)
    fig, axes = figure(2, n, figsize=(3.6 * n, 6.6), gridspec_kw={"height_ratios": [1.15, 1]})
    x, z = grid.axes()[0], grid.axes()[2]
    j = grid.shape[1] // 2
    for k, i in enumerate(picks):
        axes[0, k].remove()
        ax = fig.add_subplot(2, n, k + 1, projection="3d")
        w = np.asarray(io.load(path, i)["omega"][0], np.float64)  # one snapshot's field at a time
        isosurface(ax, grid, w, level * float(np.sqrt(np.sum(w**2, axis=0)).max()), "z", view=(12.0, -60.0),
                   title=f"t = {t_saves[i]:.3g}")
        wt = w[1][:, j, :]  # omega_theta = omega_y in the plane y = 0 (x > 0), -omega_y for x < 0
        vmax = float(np.abs(wt).max()) or 1.0
        axes[1, k].imshow(wt.T, origin="lower", extent=(x[0], x[-1], z[0], z[-1]), cmap="RdBu_r", vmin=-vmax,
                          vmax=vmax, interpolation="bilinear")
        axes[1, k].set(xlabel="x", ylabel="z" if k == 0 else None, aspect="equal")
    fig.suptitle(f"leapfrogging rings, |ω| = {level:g} max|ω| (box moving at {-float(s.params.u_inf[2]):g})")
    return save(fig, out)


CASE = Case(
    name="leapfrog-rings",
    description="two coaxial vortex rings leapfrogging in free space (gallery, no reference)",
    defaults=DEFAULTS,
    setup=setup,
)
