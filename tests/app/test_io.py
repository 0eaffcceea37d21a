"""Run files: the HDF5 layout, the XDMF companion, crash safety, kill-and-resume bit for bit."""

import json
import os
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET

import h5py
import numpy as np
import pytest
from conftest import ROOT  # noqa: E402

from jvortex.app import io, runfile
from jvortex.app.runner import chunking, output_spec, run_setup


def _dkt(steps=180):
    """The DKT case at its smallest: two free discs, collisions, walls (every kind of state leaf)."""
    resolved = runfile.apply_sets(runfile.resolve({"case": "dkt"}), ["resolution=10", f"steps={steps}"])
    return resolved, runfile.setup(resolved)


def _write(path, resolved, setup, max_steps=None, **kw):
    with io.RunWriter(str(path), setup.config.grid, output_spec(setup, resolved["output"]["velocity"]),
                      {"run": resolved, "case": resolved["case"]}, **kw) as w:
        state, _ = run_setup(setup, w, progress=False, max_steps=max_steps, velocity=resolved["output"]["velocity"])
    return state


@pytest.fixture(scope="module")
def dkt_run(tmp_path_factory):
    resolved, s = _dkt()
    resolved = runfile.apply_sets(resolved, ["output.velocity=true"])
    path = tmp_path_factory.mktemp("io") / "dkt.h5"
    state = _write(path, resolved, s)
    return path, resolved, s, state


def test_layout(dkt_run):
    path, resolved, s, state = dkt_run
    grid = s.config.grid
    nx, ny = grid.shape
    every, n_saves = chunking(s)
    with h5py.File(path, "r") as f:  # a finished run is a clean file for any HDF5 reader
        assert f["omega"].shape == (n_saves, ny, nx)  # x fastest, as XDMF/ParaView read it
        assert f["omega"].compression == "gzip" and f["omega"].chunks == (1, ny, nx)
        assert f["velocity"].shape == (n_saves, 2, ny, nx)
        assert f["series/t"].shape == (s.n_steps,)
        nb = len(s.params.bodies)
        assert nb == 3  # the container and two discs
        for i in range(nb):
            for k in io.BODY_SERIES:
                assert f[f"bodies/{i}/{k}"].shape[0] == s.n_steps, k
        assert f["bodies/0/position"].shape == (s.n_steps, 2)
        assert f["chunks"][-1].tolist() == [n_saves, s.n_steps]
        assert json.loads(f.attrs["run"]) == json.loads(json.dumps(resolved))
        np.testing.assert_array_equal(f["grid/x"][...], grid.axes()[0])
    data = io.load(str(path))
    np.testing.assert_array_equal(data["omega"][-1], np.asarray(state.omega))  # back in jvortex's (x, y) order
    np.testing.assert_array_equal(data["series"]["position"][-1], np.asarray(state.poses.position))
    assert data["series"]["force"].shape == (s.n_steps, 3, 2)
    assert data["bodies"][1]["orientation"].shape == (s.n_steps,)
    assert data["velocity"].shape == (n_saves, 2, nx, ny)
    assert data["attrs"]["run"]["case"] == "dkt"
    # the stored velocity is the Biot-Savart velocity of the stored vorticity, plus the free stream
    from jvortex.solver import operators

    u = np.asarray(operators(s.config).velocity(data["omega"][-1])) + np.asarray(s.params.u_inf)[:, None, None]
    np.testing.assert_allclose(data["velocity"][-1], u, rtol=1e-5, atol=1e-5 * np.abs(u).max())


def test_load_selected_snapshots(dkt_run):
    path, _, _, _ = dkt_run
    full = io.load(str(path))
    n = full["t"].shape[0]
    one = io.load(str(path), snapshots=-1)
    assert one["omega"].shape == (1,) + full["omega"].shape[1:] and one["snapshot_index"].tolist() == [n - 1]
    np.testing.assert_array_equal(one["omega"][0], full["omega"][-1])
    np.testing.assert_array_equal(one["velocity"][0], full["velocity"][-1])
    every = io.load(str(path), snapshots=slice(1, None, 2))
    np.testing.assert_array_equal(every["omega"], full["omega"][1::2])
    assert every["t"].shape == (n,)  # times and series are always whole
    with pytest.raises(ValueError, match=f"snapshots={n}: .* holds {n} complete snapshots"):
        io.load(str(path), snapshots=n)


def test_xdmf_names_only_readable_datasets(dkt_run):
    """Every DataItem of the XDMF resolves through h5py, with the dimensions it declares and the right values."""
    path, _, s, _ = dkt_run
    xmf = os.path.splitext(str(path))[0] + ".xmf"
    root = ET.parse(xmf).getroot()
    grids = root.findall("./Domain/Grid/Grid")
    data = io.load(str(path))
    assert len(grids) == data["t"].shape[0]
    seen = 0
    with h5py.File(path, "r") as f:
        for g, grid in enumerate(grids):
            assert float(grid.find("Time").get("Value")) == data["t"][g]
            topo = [int(d) for d in grid.find("Topology").get("Dimensions").split()]
            assert topo == list(s.config.grid.shape[::-1])
            geo = grid.find("Geometry").findall("DataItem")
            for axis, item in enumerate(geo):
                fname, name = item.text.strip().split(":")
                assert fname == os.path.basename(str(path))
                np.testing.assert_array_equal(f[name][...], s.config.grid.axes()[axis])
                assert [int(d) for d in item.get("Dimensions").split()] == list(f[name].shape)
            for att in grid.findall("Attribute"):
                slab = att.find("DataItem")
                assert slab.get("ItemType") == "HyperSlab"
                sel, ref = slab.findall("DataItem")
                fname, name = ref.text.strip().split(":")
                ds = f[name]
                assert [int(d) for d in ref.get("Dimensions").split()] == list(ds.shape)
                start, stride, count = np.array(sel.text.split(), int).reshape(3, -1)
                assert np.all(start + (count - 1) * stride < ds.shape)
                block = ds[tuple(slice(a, a + c * b, b) for a, b, c in zip(start, stride, count))]
                assert int(np.prod(block.shape)) == int(np.prod(topo))
                want = data["omega"][g] if att.get("Name") == "omega" else \
                    data["velocity"][g][{"velocity_x": 0, "velocity_y": 1}[att.get("Name")]]
                np.testing.assert_array_equal(block.reshape(topo), want.T)
                seen += 1
    assert seen == 3 * len(grids)


@pytest.mark.slow  # test_kill_9_and_resume checks the same equality through the command line by default
def test_resume_is_bit_for_bit(tmp_path):
    """Stop after 2 of 4 chunks, resume from the file: the same file as one uninterrupted run."""
    resolved, s = _dkt()
    full, part = tmp_path / "full.h5", tmp_path / "part.h5"
    _write(full, resolved, s)
    every, n_chunks = chunking(s)
    assert n_chunks >= 4
    _write(part, resolved, runfile.setup(resolved), max_steps=2 * every)
    assert io.load(str(part))["series"]["t"].shape[0] == 2 * every
    s2 = runfile.setup(resolved)
    with io.RunWriter(str(part), s2.config.grid, output_spec(s2), resume=True) as w:
        start = io.read_state(str(part), s2.state)
        assert int(start.step) == 2 * every
        run_setup(s2, w, progress=False, start=start)
    a, b = io.load(str(full)), io.load(str(part))
    for k in ("t", "step", "omega"):
        np.testing.assert_array_equal(a[k], b[k])
    for k in a["series"]:
        np.testing.assert_array_equal(a["series"][k], b["series"][k])
    with h5py.File(full, "r") as fa, h5py.File(part, "r") as fb:
        for k in fa["state"]:
            np.testing.assert_array_equal(fa["state"][k][...], fb["state"][k][...])


def test_partial_chunk_is_not_counted(tmp_path):
    """Rows written after the last commit marker (a chunk cut off) are invisible to load and dropped on resume."""
    resolved, s = _dkt(90)
    path = tmp_path / "cut.h5"
    _write(path, resolved, s)
    n = io.load(str(path))["t"].shape[0]
    every = chunking(s)[0]
    with h5py.File(path, "a", libver="latest") as f:  # as if killed after omega of one more chunk was appended
        c = f["chunks"]
        c.resize(c.shape[0] - 1, axis=0)
    data = io.load(str(path))
    assert data["t"].shape[0] == n - 1 and data["omega"].shape[0] == n - 1
    assert data["series"]["t"].shape[0] == (n - 1) * every
    with io.RunWriter(str(path), s.config.grid, output_spec(s), resume=True) as w:
        assert w.f["omega"].shape[0] == n - 1  # the cut-off rows were dropped
        assert w.f["series/t"].shape[0] == (n - 1) * every


def test_an_allocated_but_unwritten_commit_row_is_not_counted(tmp_path):
    """A stop between allocating a /chunks row and filling it (the fill value -1) must not count the chunk,
    let alone reset the counts to zero."""
    resolved, s = _dkt(90)
    path = tmp_path / "alloc.h5"
    _write(path, resolved, s)
    with h5py.File(path, "a", libver="latest") as f:
        f["chunks"].resize(f["chunks"].shape[0] + 1, axis=0)  # allocated, never written
        assert f["chunks"][-1].tolist() == [-1, -1]
    data = io.load(str(path))
    assert data["complete_chunks"] == 2 and data["t"].shape[0] == 2
    with io.RunWriter(str(path), s.config.grid, output_spec(s), resume=True) as w:
        assert w.counts == (2, 2, 90) and w.f["omega"].shape[0] == 2


def test_a_live_writer_blocks_repair_resume_and_a_second_writer(tmp_path):
    resolved, s = _dkt(90)
    path = str(tmp_path / "live.h5")
    with io.RunWriter(path, s.config.grid, output_spec(s), {"run": resolved}):
        assert io.writer_alive(path)
        for call in (lambda: io.repair(path), lambda: io.RunWriter(path, s.config.grid, output_spec(s), resume=True)):
            with pytest.raises(ValueError, match="still writing"):
                call()
    assert not io.writer_alive(path) and not os.path.exists(path + ".lock")


def test_writer_errors(tmp_path):
    resolved, s = _dkt(90)
    spec = output_spec(s)
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    with pytest.raises(ValueError, match="cannot be written"):
        io.RunWriter(str(blocker / "x.h5"), s.config.grid, spec)
    with pytest.raises(ValueError, match="exists; pass --force"):
        io.RunWriter(str(blocker), s.config.grid, spec)
    with pytest.raises(ValueError, match="does not exist"):
        io.RunWriter(str(tmp_path / "none.h5"), s.config.grid, spec, resume=True)
    with pytest.raises(ValueError, match="no such run file"):
        io.load(str(tmp_path / "none.h5"))


# ----------------------------------------------------------------- killed processes
CMD = [sys.executable, "-m", "jvortex.app.cli", "run", "cylinder-wake", "--set", "resolution=8", "--set", "x1=8.0",
       "--steps", "400", "--no-progress"]


_CACHE = {}


def _env():
    """The subprocesses' environment: float32 CPU JAX, and one persistent compilation cache for all of them
    (the killed, the resumed and the reference run compile the same chunk once)."""
    if "dir" not in _CACHE:
        import tempfile

        _CACHE["dir"] = tempfile.mkdtemp(prefix="jvortex-jax-cache-")
    env = dict(os.environ, JAX_PLATFORMS="cpu", PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""),
               JAX_COMPILATION_CACHE_DIR=_CACHE["dir"], JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
               JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES="0")
    env.pop("JAX_ENABLE_X64", None)
    return env


def _complete_chunks(path):
    try:
        with io.open_run(path) as f:
            return io._counts(f)[0]
    except (ValueError, OSError, KeyError):
        return 0


def _start_and_kill(path, sig, min_chunks=3, timeout=240):
    proc = subprocess.Popen(CMD + ["--out", path], env=_env(), cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    t0 = time.time()
    while _complete_chunks(path) < min_chunks:
        if proc.poll() is not None:
            raise AssertionError(f"the run ended before it could be killed: {proc.stderr.read()[-2000:]}")
        if time.time() - t0 > timeout:
            proc.kill()
            raise AssertionError("the run made no progress")
        time.sleep(0.02)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    return proc.returncode, err


def test_kill_9_and_resume(tmp_path):
    """SIGKILL mid-run leaves every complete chunk readable; --resume finishes it identical to an unbroken run."""
    full, cut = str(tmp_path / "full.h5"), str(tmp_path / "cut.h5")
    rc, _ = _start_and_kill(cut, signal.SIGKILL, min_chunks=2)
    assert rc == -signal.SIGKILL
    data = io.load(cut)  # readable without repair (SWMR read), complete chunks only
    n = data["complete_chunks"]
    assert n >= 2 and data["omega"].shape[0] == n and np.all(np.isfinite(data["omega"]))
    assert data["series"]["t"].shape[0] == int(data["step"][-1])
    xmf = ET.parse(os.path.splitext(cut)[0] + ".xmf").getroot()
    assert len(xmf.findall("./Domain/Grid/Grid")) >= n - 1  # the XDMF lags the marker by at most one chunk
    assert not io.is_clean(cut)  # a killed writer leaves HDF5's "open for writing" mark ...
    resumed = subprocess.run([sys.executable, "-m", "jvortex.app.cli", "run", "--from", cut, "--resume", "--no-progress"],
                             env=_env(), cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert io.is_clean(cut)  # ... which --resume repairs
    ref = subprocess.run(CMD + ["--out", full], env=_env(), cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert ref.returncode == 0, ref.stderr[-3000:]
    a, b = io.load(full), io.load(cut)
    assert a["omega"].shape == b["omega"].shape and a["omega"].dtype == np.float32
    for k in ("t", "step", "omega"):
        np.testing.assert_array_equal(a[k], b[k])
    for k in a["series"]:
        np.testing.assert_array_equal(a["series"][k], b["series"][k])


def test_sigterm_closes_the_file_cleanly(tmp_path):
    cut = str(tmp_path / "term.h5")
    rc, err = _start_and_kill(cut, signal.SIGTERM, min_chunks=2)
    assert rc == 130 and "--resume" in err, err[-2000:]
    assert io.is_clean(cut)
    assert io.load(cut)["complete_chunks"] >= 2


def test_3d_run_file_and_xdmf(tmp_path):
    """3-D vector vorticity: stored (n, 3, nz, ny, nx), XDMF 3DRectMesh with omega_x/y/z, read back in jvortex order."""
    import jax.numpy as jnp

    import jvortex as jv
    from jvortex.app.cases.base import Setup

    g = jv.Grid((8, 10, 12), 0.0, (2 * np.pi, 2.5 * np.pi, 3 * np.pi))  # equal spacing, three lengths
    x, y, z = g.mesh()
    w0 = np.stack([np.sin(z) + 0.4 * np.cos(y), 0.7 * np.sin(x) + np.cos(z), 0.4 * np.sin(y) + 0.7 * np.cos(x)])
    cfg = jv.Config(g)
    s = Setup(cfg, jv.init_state(cfg, jnp.asarray(w0)), jv.make_params(0.1, 0.1, ndim=3), 4, 2)
    path = tmp_path / "abc.h5"
    with io.RunWriter(str(path), g, output_spec(s, velocity=True), {"case": "abc"}) as w:
        state, _ = run_setup(s, w, progress=False, velocity=True)
    with h5py.File(path, "r") as f:
        assert f["omega"].shape == (2, 3, 12, 10, 8) and f["velocity"].shape == (2, 3, 12, 10, 8)
    data = io.load(str(path))
    np.testing.assert_array_equal(data["omega"][-1], np.asarray(state.omega))
    root = ET.parse(os.path.splitext(str(path))[0] + ".xmf").getroot()
    grid = root.find("./Domain/Grid/Grid")
    assert grid.find("Topology").get("TopologyType") == "3DRectMesh"
    assert grid.find("Topology").get("Dimensions") == "12 10 8"
    assert grid.find("Geometry").get("GeometryType") == "VXVYVZ"
    names = [a.get("Name") for a in grid.findall("Attribute")]
    assert names == ["omega_x", "omega_y", "omega_z", "velocity_x", "velocity_y", "velocity_z"]
