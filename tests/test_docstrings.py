"""Every public function, method and class of the core modules documents its parameters (numpydoc).

The check follows python-control's docstring tests: for each public callable (name not starting
with ``_``) defined in a module of :data:`MODULES`, ``inspect.signature`` gives the parameters, and
the docstring's ``Parameters`` section must name every one of them except ``self`` and ``cls``
(``*args`` and ``**kwargs`` may be written with or without their stars; ``a, b : float`` names
both). A class documents its constructor's parameters in the class docstring, under
``Parameters`` or, for a dataclass, ``Attributes``. numba kernels count as functions (their
``py_func`` carries the signature). Exceptions are checked only for a docstring.

A module enters :data:`MODULES` once all of its public API is documented; the list only grows.
"""
from __future__ import annotations

import importlib
import inspect
import re

import pytest

MODULES = [
    "rps3.kinematics",
    "rps3.pneumatics",
    "rps3.friction",
    "rps3.dynamics",
    "rps3.sensors",
    "rps3.trajectory",
    "rps3.velocity",
    "rps3.estimation",
    "rps3.identification",
    "rps3.control.arc",
    "rps3.control.nominal",
    "rps3.control.pid",
    "rps3.control.smc",
    "rps3.control.valve_model",
    "rps3.config.platform",
    "rps3.config.control",
    "rps3.config.estimation",
    "rps3.config.pid",
    "rps3.config.safety",
    "rps3.config.scenario",
    "rps3.config.simulate",
    "rps3.config.schema",
    "rps3.config.graph",
]

_HEADER = re.compile(r"^(\w[\w ]*)\n-{3,}\s*$", re.MULTILINE)
_ENTRY = re.compile(r"^(\*{0,2}\w+(?:\s*,\s*\*{0,2}\w+)*)\s*(?::.*)?$")


def sections(doc: str) -> dict[str, str]:
    """The numpydoc sections of a docstring: {header: body}."""
    found = list(_HEADER.finditer(doc))
    out = {}
    for i, match in enumerate(found):
        end = found[i + 1].start() if i + 1 < len(found) else len(doc)
        out[match.group(1).strip()] = doc[match.end():end]
    return out


def documented_names(doc: str, headers=("Parameters",)) -> set[str]:
    """Names that the given sections document: the unindented ``name : type`` lines."""
    names = set()
    parts = sections(doc)
    for header in headers:
        for line in parts.get(header, "").splitlines():
            if not line.strip() or line[0].isspace():
                continue
            match = _ENTRY.match(line.strip())
            if match:
                names.update(n.strip().lstrip("*") for n in match.group(1).split(","))
    return names


def signature_names(func) -> list[str]:
    """The parameters a docstring must name: the signature's, less self and cls."""
    try:
        params = inspect.signature(func).parameters
    except (TypeError, ValueError):
        return []
    return [name for name in params if name not in ("self", "cls")]


def missing_parameters(func, doc: str | None, headers=("Parameters",)) -> list[str] | None:
    """Parameters of ``func`` that ``doc`` does not document; None when there is no docstring."""
    if not doc or not doc.strip():
        return None
    names = signature_names(func)
    if not names:
        return []
    documented = documented_names(inspect.cleandoc(doc), headers)
    return [name for name in names if name not in documented]


def _unwrap(obj):
    """The Python function behind ``obj``: itself, a numba dispatcher's py_func, or None."""
    if inspect.isfunction(obj):
        return obj
    py_func = getattr(obj, "py_func", None)
    return py_func if inspect.isfunction(py_func) else None


def public_api(module_name: str):
    """(qualified name, function whose signature counts, docstring, section headers) of every
    public function, method and class defined in the module."""
    module = importlib.import_module(module_name)
    items = []
    for name, obj in sorted(vars(module).items()):
        if name.startswith("_"):
            continue
        func = _unwrap(obj)
        if func is not None:
            if func.__module__ == module_name:
                items.append((name, func, obj.__doc__, ("Parameters",)))
            continue
        if not inspect.isclass(obj) or obj.__module__ != module_name:
            continue
        if issubclass(obj, BaseException):
            items.append((name, None, obj.__doc__, ()))
            continue
        init = obj.__dict__.get("__init__")
        headers = ("Parameters", "Attributes")
        items.append((name, init if inspect.isfunction(init) else None, obj.__doc__, headers))
        for member_name, member in vars(obj).items():
            if member_name.startswith("_"):
                continue
            if isinstance(member, (staticmethod, classmethod)):
                member = member.__func__
            func = _unwrap(member)
            if func is not None:
                items.append((f"{name}.{member_name}", func, func.__doc__, ("Parameters",)))
    return items


def _cases():
    return [pytest.param(module, qualname, func, doc, headers, id=f"{module}:{qualname}")
            for module in MODULES for qualname, func, doc, headers in public_api(module)]


@pytest.mark.parametrize("module, qualname, func, doc, headers", _cases())
def test_public_callable_documents_its_parameters(module, qualname, func, doc, headers):
    assert doc and doc.strip(), f"{module}.{qualname}: no docstring"
    if func is None:
        return
    missing = missing_parameters(func, doc, headers)
    assert not missing, (f"{module}.{qualname}: the docstring's {' or '.join(headers)} section "
                         f"does not document {', '.join(missing)}")


def test_the_check_finds_an_undocumented_parameter():
    """The check fails on a docstring that leaves a parameter out, or has no Parameters section."""
    def partly(rods, posture, *, tolerance=1e-9):
        """Something.

        Parameters
        ----------
        rods : ndarray, shape (3,)
            Rod positions (m).
        tolerance : float
            Not the one left out.
        """

    def undocumented(rods):
        """No sections at all."""

    def complete(a, b, *args, **kwargs):
        """All named.

        Parameters
        ----------
        a, b : float
            Two at once.
        *args, **kwargs
            The rest.

        Returns
        -------
        posture : float
            A Returns entry is not a parameter.
        """

    assert missing_parameters(partly, partly.__doc__) == ["posture"]
    assert missing_parameters(undocumented, undocumented.__doc__) == ["rods"]
    assert missing_parameters(complete, complete.__doc__) == []
    assert missing_parameters(complete, None) is None


def test_every_declared_module_has_a_public_api():
    for module in MODULES:
        assert public_api(module), f"{module}: nothing public found (a typo in MODULES?)"
