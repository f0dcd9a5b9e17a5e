"""Typed, validated configuration: the machinery shared by every config section.

A configuration section is a frozen dataclass whose fields carry their unit and range in
``field(metadata=...)`` (use :func:`quantity`). :func:`load_section` builds one from a mapping
(parsed YAML) and refuses, with the dotted field path named:

* unknown keys (a typo must not silently fall back to a default),
* missing required keys,
* values of the wrong type, NaN or infinity,
* values outside their declared range,
* quantities written with a unit of the wrong dimension (``"6 m"`` for a pressure).

Numbers in YAML are SI. A quantity may also be written as a string with a unit, ``"6 bar"``,
``"0.2 L"``, ``"20 deg"``, which is converted to SI on load: the paper states pressures in bar,
the core always works in Pa.
"""
from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import field
from pathlib import Path
from typing import Any, Mapping

import yaml


class ConfigError(ValueError):
    """A configuration value was refused; the message names the field and the limit."""


# SI unit -> {accepted spelling: factor to SI}. Dimensionless fields use unit "1".
_UNITS: dict[str, dict[str, float]] = {
    "Pa": {"Pa": 1.0, "kPa": 1e3, "MPa": 1e6, "bar": 1e5, "mbar": 1e2},
    "m": {"m": 1.0, "mm": 1e-3, "um": 1e-6, "cm": 1e-2},
    "m^2": {"m^2": 1.0, "mm^2": 1e-6, "cm^2": 1e-4},
    "m^3": {"m^3": 1.0, "L": 1e-3, "l": 1e-3, "cm^3": 1e-6},
    "kg": {"kg": 1.0, "g": 1e-3},
    "kg*m": {"kg*m": 1.0},
    "kg*m^2": {"kg*m^2": 1.0},
    "s": {"s": 1.0, "ms": 1e-3, "us": 1e-6},
    "Hz": {"Hz": 1.0, "kHz": 1e3},
    "rad": {"rad": 1.0, "deg": math.pi / 180.0, "mrad": 1e-3},
    "rad/s": {"rad/s": 1.0},
    "m/s": {"m/s": 1.0, "mm/s": 1e-3},
    "m/s^2": {"m/s^2": 1.0},
    "N": {"N": 1.0, "kN": 1e3},
    "N/m": {"N/m": 1.0, "N/mm": 1e3},
    "N*s/m": {"N*s/m": 1.0},
    "V": {"V": 1.0, "mV": 1e-3},
    "K": {"K": 1.0},
    "W/(m^2*K)": {"W/(m^2*K)": 1.0},
    "J/(kg*K)": {"J/(kg*K)": 1.0},
    "1/s": {"1/s": 1.0},
    "1": {},
}


def quantity(default: Any = dataclasses.MISSING, *, unit: str = "1", lo: float | None = None,
             hi: float | None = None, lo_open: bool = False, doc: str = "") -> Any:
    """Declare a numeric field (scalar or list) with its SI unit and its allowed range.

    ``lo``/``hi`` are inclusive unless ``lo_open`` (then ``value > lo`` is required).

    Parameters
    ----------
    default : float or list, optional
        The default in SI units; a list becomes a tuple. Without it the field is required.
    unit : str
        The SI unit, a key of the unit table ("1" for dimensionless).
    lo, hi : float, optional
        The allowed range (SI), inclusive.
    lo_open : bool
        Require ``value > lo`` instead of ``>=``.
    doc : str
        What the field means (shown by ``ros2 param describe``).

    Returns
    -------
    dataclasses.Field
        The field, with unit, range and doc in its metadata.
    """
    if unit not in _UNITS:
        raise KeyError(f"unknown unit {unit!r} in a field declaration")
    meta = {"unit": unit, "lo": lo, "hi": hi, "lo_open": lo_open, "doc": doc}
    if isinstance(default, list):
        frozen = tuple(default)
        return field(default_factory=lambda: frozen, metadata=meta)
    return field(default=default, metadata=meta)


def _to_si(value: Any, unit: str, where: str) -> float:
    if isinstance(value, bool):
        raise ConfigError(f"{where}: expected a number in {unit}, got a boolean")
    if isinstance(value, (int, float)):
        number = float(value)
    elif isinstance(value, str):
        parts = value.split()
        if len(parts) == 1:  # YAML 1.1 reads "2.0e5" (no sign in the exponent) as a string
            parts.append(unit if unit != "1" else "")
            if not parts[1]:
                parts.pop()
        if len(parts) == 1:
            try:
                return _finite(float(parts[0]), where)
            except ValueError:
                raise ConfigError(f"{where}: {value!r} is not a number") from None
        if len(parts) != 2:
            raise ConfigError(f"{where}: expected '<number> <unit>' with unit of {unit}, got {value!r}")
        try:
            magnitude = float(parts[0])
        except ValueError:
            raise ConfigError(f"{where}: {parts[0]!r} is not a number") from None
        factors = _UNITS[unit]
        if parts[1] not in factors:
            accepted = ", ".join(factors) or "none (dimensionless)"
            raise ConfigError(f"{where}: unit {parts[1]!r} is not a unit of {unit} "
                              f"(accepted: {accepted})")
        number = magnitude * factors[parts[1]]
    else:
        raise ConfigError(f"{where}: expected a number in {unit}, got {type(value).__name__}")
    return _finite(number, where)


def _finite(number: float, where: str) -> float:
    if not math.isfinite(number):
        raise ConfigError(f"{where}: must be finite, got {number}")
    return number


def _check_range(number: float, meta: Mapping[str, Any], where: str) -> None:
    lo, hi = meta["lo"], meta["hi"]
    unit = "" if meta["unit"] == "1" else f" {meta['unit']}"        # dimensionless: no unit shown
    if lo is not None and (number <= lo if meta["lo_open"] else number < lo):
        op = ">" if meta["lo_open"] else ">="
        raise ConfigError(f"{where} = {number:g}{unit}: must be {op} {lo:g}{unit}")
    if hi is not None and number > hi:
        raise ConfigError(f"{where} = {number:g}{unit}: must be <= {hi:g}{unit}")


def _convert(value: Any, annotation: Any, meta: Mapping[str, Any], where: str) -> Any:
    origin = typing.get_origin(annotation)
    if dataclasses.is_dataclass(annotation):
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: expected a mapping for section {annotation.__name__}")
        return load_section(annotation, value, where)
    if origin is tuple:
        args = typing.get_args(annotation)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {type(value).__name__}")
        if len(args) == 2 and args[1] is Ellipsis:
            item_type = args[0]
        else:
            if len(value) != len(args):
                raise ConfigError(f"{where}: expected {len(args)} values, got {len(value)}")
            item_type = args[0]
        return tuple(_convert(v, item_type, meta, f"{where}[{i}]") for i, v in enumerate(value))
    if annotation is float:
        number = _to_si(value, meta.get("unit", "1"), where)
        if meta:
            _check_range(number, meta, where)
        return number
    if annotation is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        if meta:
            _check_range(float(value), meta, where)
        return value
    if annotation is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if annotation is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        choices = meta.get("choices") if meta else None
        if choices and value not in choices:
            raise ConfigError(f"{where} = {value!r}: must be one of {', '.join(choices)}")
        return value
    raise TypeError(f"{where}: unsupported field type {annotation!r}")


def choice(default: str, choices: tuple[str, ...], doc: str = "") -> Any:
    """Declare a string field restricted to ``choices``.

    Parameters
    ----------
    default : str
        The default, one of ``choices``.
    choices : tuple of str
        The accepted values.
    doc : str
        What the field means.

    Returns
    -------
    dataclasses.Field
        The field, with its choices in the metadata.
    """
    return field(default=default, metadata={"choices": choices, "doc": doc})


def load_section(cls: type, data: Mapping[str, Any], where: str = "") -> Any:
    """Build dataclass ``cls`` from ``data``, validating every field (see module docstring).

    Parameters
    ----------
    cls : type
        A configuration dataclass.
    data : Mapping
        The parsed YAML of that section.
    where : str
        Dotted path of the section, for error messages.

    Returns
    -------
    object
        An instance of ``cls`` in SI units.

    Raises
    ------
    ConfigError
        Naming the field and what is wrong with it.
    """
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    prefix = f"{where}." if where else ""
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"{prefix}{unknown[0]}: unknown key in {cls.__name__} "
                          f"(known: {', '.join(fields)})")
    kwargs = {}
    for name, f in fields.items():
        path = f"{prefix}{name}"
        if name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(f"{path}: required key is missing")
            continue
        kwargs[name] = _convert(data[name], hints[name], f.metadata, path)
    instance = cls(**kwargs)
    check = getattr(instance, "validate", None)
    if check is not None:
        check(where or cls.__name__)
    return instance


def merge(base: dict, overrides: dict) -> dict:
    """Nested dict merge: ``overrides`` wins, sub-mappings merge recursively.

    Parameters
    ----------
    base, overrides : dict
        The mappings; neither is modified.

    Returns
    -------
    dict
        The merged mapping.
    """
    out = dict(base)
    for key, value in overrides.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = value
    return out


def load_config(cls: type, default_path: Path, path: str | Path | None = None,
                overrides: dict | None = None) -> Any:
    """Read a YAML file, merge ``overrides`` and build the validated dataclass ``cls`` from it.

    Parameters
    ----------
    cls : type
        The configuration dataclass of the whole file.
    default_path : Path
        The packaged YAML.
    path : str or Path, optional
        Another file in the same format; default ``default_path``.
    overrides : dict, optional
        A nested mapping merged over the file (scenarios, tests, node parameters).

    Returns
    -------
    object
        An instance of ``cls``.
    """
    data = read_yaml(path or default_path)
    if overrides:
        data = merge(data, overrides)
    return load_section(cls, data)


def read_yaml(path: str | Path) -> dict[str, Any]:
    """Parse a YAML file into a mapping, with a clear error for a missing or malformed file.

    Parameters
    ----------
    path : str or Path
        The file.

    Returns
    -------
    dict
        Its top-level mapping.

    Raises
    ------
    ConfigError
        For a file that cannot be read, is not valid YAML, or is not a mapping.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read configuration ({exc.strerror})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML ({exc})") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: top level must be a mapping")
    return data


def to_dict(instance: Any) -> dict[str, Any]:
    """A section as plain SI numbers, lists and mappings (for bags and result files).

    Parameters
    ----------
    instance : object
        A configuration dataclass instance.

    Returns
    -------
    dict
        Plain values, nested like the YAML.
    """
    def plain(value: Any) -> Any:
        if isinstance(value, (tuple, list)):
            return [plain(v) for v in value]
        if isinstance(value, dict):
            return {k: plain(v) for k, v in value.items()}
        return value
    return plain(dataclasses.asdict(instance))


def parameters_of(instance: Any, prefix: str = "") -> list[tuple[str, Any, Mapping[str, Any]]]:
    """Every leaf field of a section, in declaration order: what a ROS node declares as parameters.

    Lists become tuples of numbers; names are dotted (``arc.robust_h2``).

    Parameters
    ----------
    instance : object
        A configuration dataclass instance.
    prefix : str
        Prepended to every name (for nested sections).

    Returns
    -------
    list of tuple
        (dotted name, SI value, metadata: unit, range, doc, choices) per field.
    """
    out = []
    for f in dataclasses.fields(instance):
        value = getattr(instance, f.name)
        name = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(value):
            out += parameters_of(value, f"{name}.")
        elif isinstance(value, (str, bool, int, float, tuple)):
            out.append((name, value, f.metadata))
    return out


def nested(dotted: Mapping[str, Any]) -> dict[str, Any]:
    """``{"arc.robust_h2": 80.0}`` -> ``{"arc": {"robust_h2": 80.0}}``: overrides for load_config.

    Parameters
    ----------
    dotted : Mapping
        Values by dotted name; tuples become lists.

    Returns
    -------
    dict
        The nested mapping.
    """
    out: dict[str, Any] = {}
    for name, value in dotted.items():
        *parents, leaf = name.split(".")
        level = out
        for part in parents:
            level = level.setdefault(part, {})
        level[leaf] = list(value) if isinstance(value, tuple) else value
    return out
