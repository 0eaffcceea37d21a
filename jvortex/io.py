"""HDF5 output (host side, outside the jitted step).

Layout of a run file written by :class:`RunWriter`::

    /t                      (n_saves,)          simulated time of each save
    /step                   (n_saves,)          step index of each save
    /omega                  (n_saves, *omega)   vorticity snapshots (chunked, gzip)
    /diagnostics/<name>     (n_saves, ...)      see jvortex.diagnostics.DIAGNOSTICS
    /series/<name>          (n_steps, ...)      every step: t, force, torque (per body), impulse
    attrs: config (JSON of the case parameters and the grid), case, jvortex_version

Every append is flushed, so a run that fails or is killed leaves a readable
file with every completed chunk.
"""

from __future__ import annotations

import json
import os

import h5py
import numpy as np

__all__ = ["RunWriter", "load"]


class RunWriter:
    """Append-only writer of a run's snapshots and diagnostics."""

    def __init__(self, path: str, omega_shape, attrs: dict, dtype=np.float32, force: bool = True):
        if os.path.exists(path) and not force:
            raise ValueError(f"out={path!r}: exists; pass --force to overwrite")
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        self.path = path
        self.f = h5py.File(path, "w")
        self.f.create_dataset("t", (0,), maxshape=(None,), dtype="f8")
        self.f.create_dataset("step", (0,), maxshape=(None,), dtype="i8")
        self.f.create_dataset(
            "omega", (0,) + tuple(omega_shape), maxshape=(None,) + tuple(omega_shape), dtype=dtype,
            chunks=(1,) + tuple(omega_shape), compression="gzip", compression_opts=4,
        )
        self.f.create_group("diagnostics")
        self.f.create_group("series")
        for k, v in attrs.items():
            self.f.attrs[k] = v if isinstance(v, (str, int, float)) else json.dumps(v, default=str)
        self.f.flush()

    def append(self, t, step, omega, diagnostics: dict):
        t = np.atleast_1d(np.asarray(t, "f8"))
        n0 = self.f["t"].shape[0]
        n1 = n0 + t.shape[0]
        for name, data in (("t", t), ("step", np.atleast_1d(np.asarray(step, "i8"))), ("omega", np.asarray(omega))):
            ds = self.f[name]
            ds.resize(n1, axis=0)
            ds[n0:n1] = data
        g = self.f["diagnostics"]
        for k, v in diagnostics.items():
            v = np.asarray(v, "f8")
            if k not in g:
                g.create_dataset(k, (0,) + v.shape[1:], maxshape=(None,) + v.shape[1:], dtype="f8")
            g[k].resize(n1, axis=0)
            g[k][n0:n1] = v
        self.f.flush()

    def append_series(self, series: dict):
        """Append per-step series (``Trajectory.history``: leading axis = step) under ``/series``."""
        g = self.f["series"]
        for k, v in series.items():
            v = np.asarray(v, "f8")
            if k not in g:
                g.create_dataset(k, (0,) + v.shape[1:], maxshape=(None,) + v.shape[1:], dtype="f8")
            n0 = g[k].shape[0]
            g[k].resize(n0 + v.shape[0], axis=0)
            g[k][n0:] = v
        self.f.flush()

    def close(self):
        if self.f:
            self.f.close()
            self.f = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def load(path: str) -> dict:
    """Read a run file into numpy arrays: ``{"t", "step", "omega", "diagnostics": {...}, "series": {...}, "attrs": {...}}``."""
    with h5py.File(path, "r") as f:
        out = {k: f[k][...] for k in ("t", "step", "omega")}
        out["diagnostics"] = {k: f["diagnostics"][k][...] for k in f["diagnostics"]}
        out["series"] = {k: f["series"][k][...] for k in f["series"]} if "series" in f else {}
        attrs = {}
        for k, v in f.attrs.items():
            try:
                attrs[k] = json.loads(v)
            except (TypeError, ValueError):
                attrs[k] = v
        out["attrs"] = attrs
    return out
