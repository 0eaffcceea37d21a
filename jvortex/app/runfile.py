"""Run files: a run described by a TOML file, resolved into one configuration dict.

A run file names a built-in case (``jvortex cases``) and overrides any of its
parameters; the grid and the bodies of a case are among its parameters (for
the cylinder cases ``resolution``, ``x0`` ... ``y1``, ``re``; for the
sedimentation cases ``d``, ``density``, ``width``, ``height``, ...)::

    # wake.toml
    case = "cylinder-wake"   # required: a built-in case
    steps = 400              # optional: stop after this many steps (default: the case's t_end)

    [params]                 # optional: any of the case's parameters
    re = 100.0
    resolution = 16

    [output]                 # optional
    path = "runs/wake.h5"    # default runs/<case>.h5
    velocity = false         # also store the velocity snapshots

``jvortex run wake.toml --set params.re=200 --set output.velocity=true``
overrides entries (``--set re=200`` is short for ``params.re``). The resolved
configuration (:func:`resolve`: every parameter of the case, not only those
given) is stored in the run file's ``run`` attribute, so ``jvortex run --from
results.h5`` reproduces the run, and ``--resume`` compares it with the file
it continues (:func:`differences`).
"""

from __future__ import annotations

import copy
import json
import os
import tomllib

__all__ = ["TOP_KEYS", "OUTPUT_KEYS", "read_toml", "from_results", "resolve", "apply_sets", "set_entry", "differences",
           "setup"]

#: top-level keys of a run file and what each is
TOP_KEYS = {"case": "str: a built-in case (jvortex cases)", "steps": "int >= 1: stop after this many steps",
            "params": "table: the case's parameters", "output": "table: path, velocity"}
#: keys of the ``[output]`` table
OUTPUT_KEYS = {"path": "str: the .h5 run file (default runs/<case>.h5)",
               "velocity": "bool: also store the velocity snapshots"}


def _allowed(d: dict) -> str:
    return ", ".join(f"{k} ({v})" for k, v in d.items())


def read_toml(path: str) -> dict:
    """Read a run file; errors name the file, the key and what is allowed."""
    try:
        with open(path, "rb") as f:
            raw = tomllib.load(f)
    except FileNotFoundError:
        raise ValueError(f"run file {path!r}: no such file") from None
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"run file {path!r}: not valid TOML: {e}") from None
    except OSError as e:
        raise ValueError(f"run file {path!r}: cannot be read ({e.strerror or e})") from None
    return resolve(raw, source=f"run file {path!r}")


def from_results(path: str, what: str = "--from") -> dict:
    """The resolved configuration stored in a run file written by ``jvortex run`` (its ``run`` attribute).

    ``what`` names the argument in error messages (``--from``, ``--resume``).
    """
    from jvortex.app.io import open_run

    with open_run(path) as f:
        if "run" not in f.attrs:
            raise ValueError(f"{what} {path!r}: has no 'run' attribute (not written by jvortex run)")
        raw = json.loads(f.attrs["run"])
    return resolve(raw, source=f"{what} {path!r}")


def resolve(raw: dict, source: str = "run configuration") -> dict:
    """Check ``raw`` (a parsed run file) and fill in every default.

    Returns ``{"case", "steps" (int or None), "params" (all the case's
    parameters), "output": {"path", "velocity"}}``.

    Raises:
      ValueError: naming ``source``, the key and the allowed keys or values,
        for an unknown or missing key, an unknown case, or a value of the
        wrong type.
    """
    from jvortex.app import cases

    if not isinstance(raw, dict):
        raise ValueError(f"{source}: expected a table of keys, got {type(raw).__name__}")
    unknown = sorted(set(raw) - set(TOP_KEYS))
    if unknown:
        raise ValueError(f"{source}: unknown key {unknown[0]!r}; allowed keys are {_allowed(TOP_KEYS)}")
    if "case" not in raw:
        raise ValueError(f"{source}: missing key 'case'; allowed cases are {cases.names()}")
    name = raw["case"]
    if not isinstance(name, str) or name not in cases.names():
        raise ValueError(f"{source}: case = {name!r} is not a built-in case; allowed cases are {cases.names()}")
    case = cases.get_case(name)
    steps = raw.get("steps")
    if steps is not None and (isinstance(steps, bool) or not isinstance(steps, int) or steps < 1):
        raise ValueError(f"{source}: steps = {steps!r}; expected an integer >= 1")
    params = raw.get("params", {})
    if not isinstance(params, dict):
        raise ValueError(f"{source}: params = {params!r}; expected a table of the case's parameters")
    for k, v in params.items():
        if k not in case.defaults:
            raise ValueError(f"{source}: params.{k} is not a parameter of case {name!r}; allowed keys are "
                             f"{sorted(case.defaults)}")
    p = {}
    for k, default in case.defaults.items():
        v = params.get(k, default)
        p[k] = _typed(default, v, f"{source}: params.{k}")
    output = raw.get("output", {})
    if not isinstance(output, dict):
        raise ValueError(f"{source}: output = {output!r}; expected a table with keys {_allowed(OUTPUT_KEYS)}")
    for k in output:
        if k not in OUTPUT_KEYS:
            raise ValueError(f"{source}: output.{k} is unknown; allowed keys are {_allowed(OUTPUT_KEYS)}")
    path = output.get("path", os.path.join("runs", f"{name}.h5"))
    if not isinstance(path, str) or not path:
        raise ValueError(f"{source}: output.path = {path!r}; expected a file name")
    vel = output.get("velocity", False)
    if not isinstance(vel, bool):
        raise ValueError(f"{source}: output.velocity = {vel!r}; expected true or false")
    return {"case": name, "steps": steps, "params": p, "output": {"path": path, "velocity": vel}}


def _typed(default, value, where):
    """``value`` checked against the type of ``default`` (ints are accepted for floats; lists for tuples)."""
    if isinstance(default, bool):
        ok = isinstance(value, bool)
    elif isinstance(default, int):
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif isinstance(default, float):
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        value = float(value) if ok else value
    elif isinstance(default, (tuple, list)):
        ok = isinstance(value, (tuple, list)) and len(value) == len(default) and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) for x in value)
        value = tuple(float(x) for x in value) if ok else value
    elif isinstance(default, str):
        ok = isinstance(value, str)
    else:
        ok = True
    if not ok:
        expected = f"a list of {len(default)} numbers" if isinstance(default, (tuple, list)) else \
            type(default).__name__
        raise ValueError(f"{where} = {value!r}; expected {expected} (the default is {default!r})")
    return value


def _parse_value(text: str):
    """A ``--set`` value: TOML syntax (``200``, ``true``, ``"x"``, ``[1, 2]``), else the bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_sets(resolved: dict, items) -> dict:
    """Apply ``--set key=value`` items to a resolved configuration; return the new resolved one.

    Keys: ``case``, ``steps``, ``output.path``, ``output.velocity``,
    ``params.<name>`` or a bare ``<name>`` of the case's parameters. Values
    are TOML values (``--set re=200``, ``--set output.velocity=true``,
    ``--set x0=[1.0, 2.0]``); a bare word, or anything given for a text
    parameter, is taken as the text itself. ``case=...`` is applied first:
    the other keys then refer to the new case, whose parameters start from
    its defaults (and whose default output path replaces the old case's).
    """
    from jvortex.app import cases

    pairs = []
    for item in items or []:
        if "=" not in item:
            raise ValueError(f"--set {item!r}: expected key=value, e.g. --set re=200")
        key, text = (t.strip() for t in item.split("=", 1))
        pairs.append((key, text))
    raw = copy.deepcopy(resolved)
    for key, text in pairs:
        if key == "case":
            if text not in cases.names():
                raise ValueError(f"--set case={text!r}: not a built-in case; allowed cases are {cases.names()}")
            output = dict(raw["output"])
            if output.get("path") == os.path.join("runs", f"{raw['case']}.h5"):
                output.pop("path")  # the old case's default: the new case has its own
            raw = {"case": text, "steps": raw["steps"], "output": output}
    case = cases.get_case(raw["case"])
    allowed = ["case", "steps"] + [f"output.{k}" for k in OUTPUT_KEYS] + [f"params.{k}" for k in case.defaults]
    for key, text in pairs:
        if key == "case":
            continue
        if key in case.defaults:
            key = f"params.{key}"
        if key not in allowed:
            raise ValueError(f"--set {key}: unknown key; allowed keys are {allowed}")
        value = _parse_value(text)
        is_text = key == "output.path" or (key.startswith("params.") and isinstance(case.defaults[key[7:]], str))
        if is_text and not isinstance(value, str):
            value = text  # e.g. a kernel or a path that looks like a number
        set_entry(raw, key, value)
    return resolve(raw, source="--set")


def set_entry(raw: dict, key: str, value):
    """Set ``key`` (``steps``, ``output.path``, ``params.re``, ...) of a configuration dict to ``value``."""
    if "." in key:
        group, sub = key.split(".", 1)
        raw.setdefault(group, {})[sub] = value
    else:
        raw[key] = value


def differences(a: dict, b: dict, prefix: str = "") -> list[str]:
    """Entries where two resolved configurations differ, as ``"key: A != B"`` lines."""
    out = []
    for k in sorted(set(a) | set(b)):
        va, vb = a.get(k, "<missing>"), b.get(k, "<missing>")
        if isinstance(va, dict) and isinstance(vb, dict):
            out += differences(va, vb, f"{prefix}{k}.")
        elif _norm(va) != _norm(vb):
            out.append(f"{prefix}{k}: {va!r} != {vb!r}")
    return out


def _norm(v):
    return json.loads(json.dumps(v, default=str))


def setup(resolved: dict):
    """The :class:`~jvortex.app.cases.base.Setup` of a resolved configuration (its ``steps`` applied)."""
    from jvortex.app import cases

    case = cases.get_case(resolved["case"])
    s = case.setup(dict(resolved["params"]))
    steps = resolved["steps"]
    if steps is not None:
        steps = int(steps)
        if steps < s.save_every:
            s.save_every = steps  # one chunk, one snapshot at the end
        elif steps % s.save_every:
            lo = s.save_every * (steps // s.save_every)
            raise ValueError(f"steps = {steps}: case {case.name!r} saves a snapshot every {s.save_every} steps "
                             f"(one chunk each), so steps must be below {s.save_every} or a multiple of it, e.g. "
                             f"{lo} or {lo + s.save_every}")
        s.n_steps = steps
    return s
