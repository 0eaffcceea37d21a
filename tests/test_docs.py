"""Every module and every public function or class has a docstring.

Public means: named in the module's ``__all__`` (or, for a module without one,
such as the case modules, defined in the module under a name without a
leading underscore). The test imports the modules only; it runs nothing.
All offenders are reported in one failure message.
"""

import functools
import importlib
import inspect
import pkgutil
import re

import jax

import jvortex

MODULES = ["jvortex"] + sorted(
    m.name for m in pkgutil.walk_packages(jvortex.__path__, "jvortex.") if not m.name.endswith("__main__")
)

MIN_CHARS = 20

# dataclasses and NamedTuples without a docstring get one made from their signature, e.g. "Grid(shape, lo, hi)"
_GENERATED = re.compile(r"^\w+\(.*\)$", re.DOTALL)


def _is_documentable(obj):
    """Functions (plain, jitted, custom_jvp/vjp, partials) and classes."""
    if inspect.isclass(obj) or inspect.isroutine(obj):
        return True
    if isinstance(obj, (jax.custom_jvp, jax.custom_vjp, functools.partial)):
        return True
    return callable(obj) and hasattr(obj, "__wrapped__")


def _own_doc(obj):
    """The object's own docstring (not one inherited from a base class), stripped; '' if none."""
    doc = obj.__dict__.get("__doc__") if inspect.isclass(obj) else getattr(obj, "__doc__", None)
    if not isinstance(doc, str):
        return ""
    doc = inspect.cleandoc(doc).strip()
    if inspect.isclass(obj) and _GENERATED.match(doc) and doc.startswith(obj.__name__ + "("):
        return ""
    return doc


def _public_names(module):
    names = getattr(module, "__all__", None)
    if names is not None:
        return list(names)
    return [
        n
        for n, v in vars(module).items()
        if not n.startswith("_") and getattr(v, "__module__", None) == module.__name__
    ]


def _offenders():
    out, seen = [], set()
    for name in MODULES:
        module = importlib.import_module(name)
        doc = inspect.cleandoc(module.__doc__ or "").strip()
        if len(doc) < MIN_CHARS:
            out.append(f"{name}: module docstring missing or shorter than {MIN_CHARS} characters")
        for attr in _public_names(module):
            obj = getattr(module, attr, None)
            if obj is None:
                out.append(f"{name}.{attr}: named in __all__ but not defined")
                continue
            if not _is_documentable(obj) or id(obj) in seen:
                continue
            seen.add(id(obj))
            if len(_own_doc(obj)) < MIN_CHARS:
                home = getattr(obj, "__module__", None) or name
                where = "" if home == name else f" (defined in {home})"
                out.append(f"{name}.{attr}{where}: docstring missing or shorter than {MIN_CHARS} characters")
    return out


def test_layers_import_one_way():
    """Imports run from the application down to the core, and no module imports another's private names.

    Reads every module's source (import statements only), so a new module is covered as soon as it exists.
    """
    import ast

    order = {"core": 0, "bodies": 1, "solver": 2, "workflows": 3, "app": 4}
    bad = []
    for name in MODULES:
        if name == "jvortex":
            continue
        layer = name.split(".")[1]
        module = importlib.import_module(name)
        tree = ast.parse(inspect.getsource(module))
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("jvortex"):
                parts = node.module.split(".")
                # "from jvortex import solver" imports the layer "solver"; anything else from the root is the
                # public API, which only the application may use
                targets = [parts[1]] if len(parts) > 1 else [a.name for a in node.names]
                if node.level:
                    bad.append(f"{name}: relative import (use absolute jvortex.<layer> imports)")
                for target in targets:
                    if target not in order:
                        if layer != "app":
                            bad.append(f"{name} imports {target} from the package root")
                    elif order[target] > order[layer]:
                        bad.append(f"{name} imports {node.module}.{target} (layer {target} is above {layer})")
                for alias in node.names:
                    if alias.name.startswith("_") and not alias.name.startswith("__"):
                        bad.append(f"{name} imports the private name {node.module}.{alias.name}")
    assert not bad, "\n  ".join(["import graph:"] + bad)


def test_every_public_function_and_class_has_a_docstring():
    offenders = _offenders()
    assert not offenders, f"{len(offenders)} without a docstring:\n  " + "\n  ".join(offenders)
