"""Pictures (matplotlib, Agg backend; host side)."""

from __future__ import annotations

import os

import numpy as np

__all__ = ["figure", "legend_once", "plot_vorticity", "plot_forces", "plot_trajectories", "save", "body_outlines", "bodies_now",
           "plot_run", "animate_run"]


def figure(*args, **kwargs):
    """``matplotlib.pyplot.subplots(*args, **kwargs)`` on the non-interactive Agg backend; returns ``(fig, axes)``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt.subplots(*args, **kwargs)


def legend_once(ax, **kwargs):
    """A legend with one entry per label (series plotted point by point repeat theirs)."""
    handles, labels = ax.get_legend_handles_labels()
    unique = dict(zip(labels, handles))
    return ax.legend(unique.values(), unique.keys(), **kwargs)


def save(fig, path):
    """Write ``fig`` to ``path`` (110 dpi, tight box), creating the directories; close the figure; return ``path``."""
    import matplotlib.pyplot as plt

    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def vorticity_image(ax, grid, omega, title=None, vmax=None):
    """Draw a 2-D vorticity field (3-D: the vorticity magnitude on the mid plane z)."""
    omega = np.asarray(omega)
    if grid.ndim == 3:
        mid = grid.shape[2] // 2
        omega = np.sqrt(np.sum(omega[..., mid] ** 2, axis=0))
        cmap, vmin = "viridis", 0.0
        vmax = vmax or float(omega.max()) or 1.0
    else:
        cmap = "RdBu_r"
        vmax = vmax or float(np.abs(omega).max()) or 1.0
        vmin = -vmax
    extent = (grid.lower[0], grid.upper[0], grid.lower[1], grid.upper[1])
    im = ax.imshow(omega.T, origin="lower", extent=extent, cmap=cmap, vmin=vmin, vmax=vmax, interpolation="nearest")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    if title:
        ax.set_title(title)
    return im


def body_outlines(ax, grid, bodies, t, color="k", fill="0.85"):
    r"""Draw each body at time ``t`` (2-D): its interior (:math:`\phi > 0`) filled with ``fill`` (``None``: not
    filled) and its zero level set.

    Penalization keeps the vorticity inside the bodies (it must: the circulation budget), and that
    interior field, a sheet of opposite sign just inside the surface, would show as speckle at the
    body's edge; the fill covers it, so the picture shows the flow."""
    if grid.ndim != 2 or not bodies:
        return
    import jax.numpy as jnp

    from jvortex.bodies.fields import grid_period
    from jvortex.bodies.motions import level_set

    x = jnp.asarray(np.stack(grid.mesh(), axis=-1))
    X, Y = grid.mesh()
    for b in bodies:
        phi = np.asarray(level_set(b, x, t, grid_period(grid)))
        if fill is not None:
            ax.contourf(X, Y, phi, levels=[0.0, np.inf], colors=[fill], zorder=2)
        ax.contour(X, Y, phi, levels=[0.0], colors=color, linewidths=1.0, zorder=3)


def plot_vorticity(grid, omega, path, title=None, bodies=(), t=0.0, vmax=None, xlim=None, ylim=None):
    """Write a PNG of the vorticity to ``path``, with the outlines of ``bodies`` at time ``t``."""
    fig, ax = figure(figsize=(5.5, 4.5) if not bodies else (9, 4.5))
    im = vorticity_image(ax, grid, omega, title, vmax=vmax)
    body_outlines(ax, grid, bodies, t)
    if xlim:
        ax.set_xlim(*xlim)
    if ylim:
        ax.set_ylim(*ylim)
    fig.colorbar(im, ax=ax, label="vorticity" if grid.ndim == 2 else "|vorticity| (z mid-plane)")
    return save(fig, path)


def plot_forces(series, dt, path, u_ref=None, length=None, title=None):
    """Write a PNG of each body's force history (``Trajectory.history`` / ``history["series"]``).

    With ``u_ref`` and ``length`` the forces are drawn as coefficients
    :math:`F/(\tfrac12\rho U^2 L)` (x: drag, y: lift), else per unit density.
    """
    t = np.asarray(series["t"]) - dt
    f = np.asarray(series["force"])
    scale = 1.0 / (0.5 * u_ref**2 * length) if (u_ref and length) else 1.0
    names = ("C_D", "C_L") if scale != 1.0 else ("F_x", "F_y")
    fig, ax = figure(figsize=(8, 3.8))
    for b in range(f.shape[1]):
        for k in range(min(2, f.shape[2])):
            ax.plot(t[1:], scale * f[1:, b, k], label=f"body {b}: {names[k]}")
    ax.set(xlabel="t", ylabel="coefficient" if scale != 1.0 else "force / density", title=title)
    ax.legend(fontsize=8)
    return save(fig, path)


def bodies_now(params, state):
    """The bodies of ``params`` at the state's time: free bodies at their current poses."""
    from jvortex.bodies.motions import at

    return tuple(at(b, state.poses, i, state.t) for i, b in enumerate(params.bodies))


def plot_trajectories(grid, omega, series, bodies, path, title=None, free=None, vmax=None, t=None):
    """Write a PNG of the vorticity with the bodies' outlines and the paths of the free ones.

    ``series`` is ``history["series"]`` (its ``position``, ``(n_steps, n_bodies, 2)``);
    ``bodies`` the bodies at the time ``t`` of ``omega`` (:func:`bodies_now`; default:
    the last time of ``series``).
    """
    from jvortex.bodies.motions import is_free

    free = [is_free(b) for b in bodies] if free is None else free
    fig, ax = figure(figsize=(5, 8) if grid.length[1] > 1.5 * grid.length[0] else (9, 4.5))
    im = vorticity_image(ax, grid, omega, title, vmax=vmax)
    t = float(np.asarray(series["t"])[-1]) if t is None else float(t)
    body_outlines(ax, grid, bodies, t)
    pos = np.asarray(series["position"])
    for i, f in enumerate(free):
        if f:
            ax.plot(pos[:, i, 0], pos[:, i, 1], lw=1.2, label=f"body {i}")
    if any(free):
        ax.legend(fontsize=8, loc="upper right")
    fig.colorbar(im, ax=ax, label="vorticity", shrink=0.7)
    return save(fig, path)


# ----------------------------------------------------------------- pictures of a run file
def _run_context(path, snapshots=None):
    """``(data, setup)``: a run file's arrays (:func:`jvortex.app.io.load`, the selected snapshots) and its setup."""
    from jvortex.app import io, runfile

    data = io.load(path, snapshots)
    if data["complete_chunks"] == 0:
        raise ValueError(f"path={path!r}: holds no complete chunk yet (nothing to draw)")
    run = data["attrs"].get("run")
    if run is None:
        raise ValueError(f"path={path!r}: has no 'run' attribute (not written by jvortex run)")
    return data, runfile.setup(runfile.resolve(run, source=f"{path!r}"))


def _bodies_at(setup, data, index):
    """The bodies at snapshot ``index``: free bodies at their recorded pose of that step."""
    from jvortex.bodies.motions import Pose, at

    bodies = tuple(setup.params.bodies)
    if not bodies:
        return bodies
    t = float(data["t"][index])
    row = int(data["step"][index]) - int(setup.state.step) - 1
    s = data["series"]
    kin = Pose(*(np.asarray(s[k][row]) for k in ("position", "orientation", "velocity", "angular_velocity")))
    return tuple(at(b, kin, i, t) for i, b in enumerate(bodies))


def _snapshot(path, index, name):
    """``index`` (``name`` in errors) checked against the complete snapshots of ``path``, as an index >= 0."""
    from jvortex.app import io

    with io.open_run(path) as f:
        n = io._counts(f)[1]
    if n == 0:
        raise ValueError(f"path={path!r}: holds no complete chunk yet (nothing to draw)")
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not -n <= index < n:
        raise ValueError(f"{name}={index!r}: {path!r} holds {n} snapshots; allowed are {-n} .. {n - 1}")
    return int(index) % n


def plot_run(path: str, index: int = -1, out: str | None = None) -> str:
    r"""Draw snapshot ``index`` of a run file: the vorticity with the body outlines, and the force history.

    The left panel is the vorticity (3-D: its magnitude on the mid plane z)
    with each body's zero level set at that time and the paths of free
    bodies; the right panel the force coefficients
    :math:`C = F / (\tfrac12 U^2 L)` of every body over the run (forces per
    unit density where the case has no reference scales) with the
    snapshot's time marked. Writes ``out`` (default ``<run>.png``) and
    returns its path.
    """
    from jvortex.bodies.motions import is_free

    i = _snapshot(path, index, "index")
    data, setup = _run_context(path, i)  # the fields of snapshot i only
    grid = setup.config.grid
    bodies = _bodies_at(setup, data, i)
    t = float(data["t"][i])
    has_force = bool(bodies) and "force" in data["series"]
    fig, axes = figure(1, 2 if has_force else 1, figsize=(13, 4.6) if has_force else (6, 4.6),
                       gridspec_kw={"width_ratios": [1.5, 1]} if has_force else None)
    ax = axes[0] if has_force else axes
    im = vorticity_image(ax, grid, data["omega"][0], f"{data['attrs'].get('case', '')}, t = {t:.4g}",
                         vmax=setup.extras.get("vmax"))
    body_outlines(ax, grid, bodies, t)
    if bodies and grid.ndim == 2:
        row = int(data["step"][i]) - int(setup.state.step)
        pos = np.asarray(data["series"]["position"])[:row]
        for b, body in enumerate(bodies):
            if is_free(body):
                ax.plot(pos[:, b, 0], pos[:, b, 1], lw=1.0)
    fig.colorbar(im, ax=ax, shrink=0.85)
    if has_force:
        ax = axes[1]
        s = data["series"]
        dt = float(data["attrs"].get("config", {}).get("dt", 0.0))
        ts = np.asarray(s["t"]) - dt
        f = np.asarray(s["force"])
        u_ref, length = setup.extras.get("u_ref"), setup.extras.get("length")
        scale = 1.0 / (0.5 * u_ref**2 * length) if (u_ref and length) else 1.0
        names = ("C_D", "C_L") if scale != 1.0 else ("F_x", "F_y")
        for b in range(f.shape[1]):
            for k in range(min(2, f.shape[2])):
                ax.plot(ts[1:], scale * f[1:, b, k], lw=1.0, label=f"body {b}: {names[k]}")
        ax.axvline(t, color="0.5", lw=0.8, ls="--")
        ax.set(xlabel="t", ylabel="coefficient" if scale != 1.0 else "force / density", title="forces")
        ax.legend(fontsize=8)
    return save(fig, out or os.path.splitext(path)[0] + ".png")


def animate_run(path: str, out: str | None = None, fps: int = 10, stride: int = 1, start: int = 0) -> str:
    """Write an animation of a run file's vorticity snapshots with the bodies' outlines.

    ``out`` ends in ``.gif`` (Pillow, default ``<run>.gif``) or ``.mp4``
    (needs ``ffmpeg`` on the PATH); every ``stride``-th snapshot from index ``start``, ``fps``
    frames per second, one colour scale for the whole film (the largest
    |omega| of the frames). Returns the path written.
    """
    import matplotlib.animation as animation

    for name, v in (("fps", fps), ("stride", stride)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise ValueError(f"{name}={v!r}: must be an integer >= 1")
    out = out or os.path.splitext(path)[0] + ".gif"
    ext = os.path.splitext(out)[1].lower()
    if ext not in (".gif", ".mp4"):
        raise ValueError(f"out={out!r}: the animation is written as .gif or .mp4")
    if ext == ".mp4" and not animation.writers.is_available("ffmpeg"):
        raise ValueError(f"out={out!r}: .mp4 needs ffmpeg on the PATH, which this machine lacks; write a .gif")
    start = _snapshot(path, start, "start")
    data, setup = _run_context(path, slice(start, None, int(stride)))  # only the frames' fields
    grid = setup.config.grid
    frames = [int(i) for i in data["snapshot_index"]]
    omega = data["omega"]  # omega[k] is snapshot frames[k]
    if grid.ndim == 3:
        mid = grid.shape[2] // 2
        vmax = float(max(np.sqrt(np.sum(w[..., mid] ** 2, axis=0)).max() for w in omega)) or 1.0
    else:
        vmax = setup.extras.get("vmax") or float(np.abs(omega).max()) or 1.0
    fig, ax = figure(figsize=(8, 4.5) if grid.length[0] >= grid.length[1] else (4.5, 8))
    fig.colorbar(vorticity_image(ax, grid, omega[0], vmax=vmax), ax=ax, shrink=0.85)

    def draw(k):
        ax.clear()
        i = frames[k]
        t = float(data["t"][i])
        vorticity_image(ax, grid, omega[k], f"{data['attrs'].get('case', '')}, t = {t:.4g}", vmax=vmax)
        body_outlines(ax, grid, _bodies_at(setup, data, i), t)
        return []

    anim = animation.FuncAnimation(fig, draw, frames=len(frames), blit=False)
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    writer = animation.PillowWriter(fps=int(fps)) if ext == ".gif" else animation.FFMpegWriter(fps=int(fps))
    anim.save(out, writer=writer, dpi=90)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return out
