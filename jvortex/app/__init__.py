"""The application: named cases, the host-side runner, run files and the command line.

* :mod:`~jvortex.app.cases` — named setups with their reference data, tolerances and pictures;
* :mod:`~jvortex.app.runner` — the chunked host loop (progress bar, errors, background writes);
* :mod:`~jvortex.app.io` — crash-safe HDF5 run files and their XDMF description;
* :mod:`~jvortex.app.runfile` — TOML run files and ``--set`` overrides;
* :mod:`~jvortex.app.cli` — ``jvortex cases / run / plot / animate / repair / validate / bench``;
* :mod:`~jvortex.app.plotting` — the pictures and films;
* :mod:`~jvortex.app.bench` — the benchmarks;
* :mod:`~jvortex.app.interop` — jax-cfd grids and initial fields.

The top of the import graph: nothing below imports it.
"""
