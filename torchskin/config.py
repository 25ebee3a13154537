"""Configuration files and data locations, read the same way by every command and script.

``load_config`` reads a YAML mapping with one-line errors naming the file (and the
line of a syntax error); ``check_fields`` checks a config section against a dataclass
schema (unknown keys with the nearest valid ones, types, ranges); ``check_model_bounds`` and
``check_fixed`` check fit ranges and held values against the model registry's parameter
tables; ``resolve_path``
resolves a relative path in a config against its base folder (:func:`config_base_dir`: a config file's
folder, the working folder for a packaged config); ``packaged_configs``, ``packaged_config_text``
and ``load_packaged_config`` read the default configs that ship inside the package
(``torchskin/configs/*.yaml``); ``data_dir`` finds a data set from an explicit path or
``$TORCHSKIN_DATA/<set>``.
"""
from __future__ import annotations

import dataclasses
import difflib
import math
import os
import types
import typing
from importlib import resources
from pathlib import Path
from typing import Union

from .errors import ConfigError

DATA_VARIABLE = "TORCHSKIN_DATA"


def packaged_configs() -> tuple[str, ...]:
    """The names of the configs that ship inside the package (``torchskin/configs/NAME.yaml``), sorted.

    Example:
        >>> packaged_configs()
        ('age_study', 'curet', 'joint', 'sweep')
    """
    folder = resources.files("torchskin") / "configs"
    return tuple(sorted(f.name[:-len(".yaml")] for f in folder.iterdir() if f.name.endswith(".yaml")))


def _packaged(name: str):
    if name not in packaged_configs():
        raise ConfigError(f"config name: {name!r} is not a packaged config; "
                          f"expected one of {', '.join(packaged_configs())}")
    return resources.files("torchskin") / "configs" / f"{name}.yaml"


def packaged_config_text(name: str) -> str:
    """The text (comments included) of the packaged config ``name`` (one of :func:`packaged_configs`).

    Raises:
        ConfigError: ``name`` is not a packaged config (the names listed).
    """
    return _packaged(name).read_text(encoding="utf-8")


def load_packaged_config(name: str) -> dict:
    """The packaged config ``name`` as a dict (:func:`load_config`); its relative paths are
    against the working folder (:func:`config_base_dir` of ``None``), never the package's."""
    with resources.as_file(_packaged(name)) as path:
        return load_config(path)


def config_base_dir(path: str | os.PathLike | None) -> Path:
    """The folder a config's relative paths are taken against: the folder of the config file ``path``,
    or, for a packaged config (``path`` None), the working folder (as ``.``: its paths stay relative,
    and are shown as written), so that nothing is written into the installed package.

    Example:
        >>> str(config_base_dir("/runs/configs/joint.yaml"))
        '/runs/configs'
        >>> str(config_base_dir(None))
        '.'
    """
    return Path() if path is None else Path(path).parent


def load_config(path: str | os.PathLike) -> dict:
    """Read a YAML config file into a dict (an empty file gives ``{}``).

    Raises:
        FileNotFoundError: no such file.
        IsADirectoryError: ``path`` is a folder.
        ConfigError: a YAML syntax error (``file:line:column: message``), bytes that
            are not UTF-8 (with their offset), or a top level that is not a mapping.

    Example:
        >>> import tempfile, pathlib
        >>> p = pathlib.Path(tempfile.mkdtemp()) / "c.yaml"
        >>> _ = p.write_text("models: [lambertian]\\nout: results\\n")
        >>> load_config(p)
        {'models': ['lambertian'], 'out': 'results'}
        >>> _ = p.write_text("models: [lambertian\\nout: results\\n")
        >>> load_config(p)                               # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        torchskin.errors.ConfigError: .../c.yaml:2:4: YAML syntax error: expected ',' or ']', but got ':'
    """
    import yaml

    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(f"config: {path} is a directory, not a YAML file")
    if not path.is_file():
        raise FileNotFoundError(f"config: no such file {path}")
    raw = path.read_bytes()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at byte offset {exc.start})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"{path}:{mark.line + 1}:{mark.column + 1}" if mark is not None else str(path)
        problem = " ".join(str(exc.problem or exc.context or "invalid YAML").split())
        raise ConfigError(f"{where}: YAML syntax error: {problem}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: YAML error: {' '.join(str(exc).split())}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of keys to values at the top level, "
                          f"got {type(data).__name__}")
    return data


def field_range(lo=None, hi=None, choices=None) -> dict:
    """Metadata of a schema field for :func:`check_fields`: inclusive bounds and the allowed values
    (of the value, or of each element of a list)."""
    return {"min": lo, "max": hi, "choices": choices}


# a seed field: the seeds reach numpy and scikit-learn, whose seeds are 32-bit
SEED = field_range(0, 2 ** 32 - 1)


def nearest(key, valid) -> str:
    """``"did you mean 'a' or 'b'? "`` for the valid names closest to ``key`` (``""`` when none is close).

    Example:
        >>> nearest("perms", ["permutations", "folds"])
        "did you mean 'permutations'? "
    """
    key, valid = str(key), [v for v in valid if isinstance(v, str)]     # no spelling near a number
    # a shared start ('perms' → 'permutations') first, then difflib's similar spellings
    close = [v for v in valid if len(key) >= 3 and v.startswith(key[:4])]
    close += [v for v in difflib.get_close_matches(key, list(valid), n=3, cutoff=0.6) if v not in close]
    close = close[:3]
    return f"did you mean {' or '.join(repr(c) for c in close)}? " if close else ""


def _type_ok(value, hint) -> bool:
    origin = typing.get_origin(hint)
    if origin in (Union, types.UnionType):
        return any(_type_ok(value, h) for h in typing.get_args(hint))
    if hint is type(None):
        return value is None
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if origin in (list, tuple):
        # a YAML sequence is a list: either fits either, element by element
        items = typing.get_args(hint)
        if origin is tuple and len(items) > 1 and Ellipsis not in items:      # tuple[float, float, float]
            return isinstance(value, (list, tuple)) and len(value) == len(items) and \
                all(_type_ok(v, h) for v, h in zip(value, items))
        return isinstance(value, (list, tuple)) and all(_type_ok(v, items[0]) for v in value if items)
    return isinstance(value, origin or hint)


def _type_name(hint) -> str:
    origin = typing.get_origin(hint)
    if origin in (Union, types.UnionType):
        return " or ".join(_type_name(h) for h in typing.get_args(hint))
    if origin in (list, tuple):
        items = typing.get_args(hint)
        if origin is tuple and len(items) > 1 and Ellipsis not in items:
            return f"a list of {len(items)} {' and '.join(dict.fromkeys(_type_name(h) for h in items))}"
        return f"a list of {_type_name(items[0])}" if items else "a list"
    return "null" if hint is type(None) else {"dict": "a mapping", "list": "a list"}.get(hint.__name__, hint.__name__)


def check_value(where: str, value, hint, meta) -> None:
    """Refuse ``value`` unless it is of type ``hint``, finite and within ``meta`` (:func:`field_range`).

    Raises:
        ConfigError: ``"<where>: expected …, got …"``, naming the nearest allowed value of a choice.
    """
    lo, hi, choices = meta.get("min"), meta.get("max"), meta.get("choices")
    if not _type_ok(value, hint):
        expected = f"one of {list(choices)}" if choices is not None else _type_name(hint)
        raise ConfigError(f"{where}: expected {expected}, got {value!r}")
    for v in value if isinstance(value, (list, tuple)) else [value]:
        if isinstance(v, float) and not math.isfinite(v):
            raise ConfigError(f"{where}: expected a finite number, got {v!r}")
        if isinstance(v, (int, float)) and not isinstance(v, bool) and \
                ((lo is not None and v < lo) or (hi is not None and v > hi)):
            bound = f"≥ {lo}" if hi is None else f"≤ {hi}" if lo is None else f"in [{lo}, {hi}]"
            raise ConfigError(f"{where}: expected a value {bound}, got {v!r}")
    if choices is not None and value is not None:       # None passes where the type allows it
        bad = [v for v in (value if isinstance(value, (list, tuple)) else [value]) if v not in choices]
        if bad:
            raise ConfigError(f"{where}: unknown {', '.join(map(repr, bad))}; {nearest(bad[0], choices)}"
                              f"expected one of {list(choices)}")


def check_fields(schema, value: dict, source: str, section: str | None = None) -> None:
    """Check the keys and values of ``value`` against the fields of dataclass ``schema``: their
    type hints and :func:`field_range` metadata. ``source`` (the config file) and ``section``
    begin every message.

    Raises:
        ConfigError: an unknown key (with the nearest valid ones), a value of the wrong type or out
            of range, in one line.

    Example:
        >>> from dataclasses import dataclass, field
        >>> @dataclass
        ... class Fit:
        ...     folds: int = field(default=5, metadata=field_range(2))
        >>> check_fields(Fit, {"folds": 3}, "c.yaml", "fit")
        >>> check_fields(Fit, {"fold": 3}, "c.yaml", "fit")
        Traceback (most recent call last):
        ...
        torchskin.errors.ConfigError: c.yaml: fit: unknown key 'fold'; did you mean 'folds'? valid keys: folds
        >>> check_fields(Fit, {"folds": 1}, "c.yaml", "fit")
        Traceback (most recent call last):
        ...
        torchskin.errors.ConfigError: c.yaml: fit.folds: expected a value ≥ 2, got 1
    """
    fields = {f.name: f for f in dataclasses.fields(schema)}
    hints = typing.get_type_hints(schema)
    check_keys(f"{source}: {section}" if section else source, value, fields)
    prefix = f"{source}: {section}." if section else f"{source}: "
    for key, v in value.items():
        check_value(f"{prefix}{key}", v, hints[key], fields[key].metadata)


def check_options(options) -> None:
    """Refuse a field of the dataclass instance ``options`` that has :func:`field_range` metadata and whose
    value is not of its type or lies outside that range: the rule a config section's fields are read by
    (:func:`check_fields`), for options made in code. Fields without a range are not checked.

    Raises:
        ConfigError (an :class:`~torchskin.errors.InputError`): ``"<field>: expected …, got …"``.

    Example:
        >>> from dataclasses import dataclass, field
        >>> @dataclass
        ... class Fit:
        ...     folds: int = field(default=5, metadata=field_range(2))
        >>> check_options(Fit(folds=1))
        Traceback (most recent call last):
        ...
        torchskin.errors.ConfigError: folds: expected a value ≥ 2, got 1
    """
    hints = typing.get_type_hints(type(options))
    for f in dataclasses.fields(options):
        if f.metadata:
            check_value(f.name, getattr(options, f.name), hints[f.name], f.metadata)


def check_keys(where: str, value, valid) -> None:
    """Refuse a key of ``value`` that is not in ``valid``, naming the nearest valid ones.

    Raises:
        ConfigError: ``"<where>: unknown key 'k'; did you mean …? valid keys: …"``.
    """
    for key in value:
        if key not in valid:
            raise ConfigError(f"{where}: unknown key {key!r}; {nearest(key, valid)}valid keys: {', '.join(valid)}")


def _registry():
    # the model registry, imported on first use: reading a config file needs no model
    from .models import registry

    return registry


def finite_number(value) -> bool:
    """Whether ``value`` is an int or float (not a bool) and finite."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def unknown_parameter(where: str, name, known) -> ConfigError:
    """The error for a parameter name ``name`` not among ``known``, naming the nearest ones."""
    return ConfigError(f"{where}: unknown parameter {name!r}; {nearest(name, known)}expected one of {list(known)}")


def parameters_of(models) -> tuple[str, ...]:
    """Every parameter name of the registry models ``models``, in their order, each once."""
    return tuple(dict.fromkeys(p for m in models for p in _registry().build_model(m).parameter_names()))


def check_fixed(fixed, models, where: str) -> None:
    """Held values ``{parameter: value}``: each a parameter of one of the registry ``models`` at
    least, its value finite and within the bounds of every model that has it.

    Raises:
        ConfigError: ``"<where>: unknown parameter …"`` or ``"<where>.<name>: expected …"``.

    Example:
        >>> check_fixed({"nn": 1.3}, ["rh-exponential"], "fit.fixed")
        Traceback (most recent call last):
        ...
        torchskin.errors.ConfigError: fit.fixed: unknown parameter 'nn'; did you mean 'n'? expected one of ['slope', 'sub_slope', 'beta', 'n']
    """
    if fixed is None:
        return
    known = parameters_of(models)
    for name, value in fixed.items():
        if name not in known:
            raise unknown_parameter(where, name, known)
        if not finite_number(value):
            raise ConfigError(f"{where}.{name}: expected a finite number, got {value!r}")
        for m in models:
            probe = _registry().build_model(m)
            if name in probe.parameter_names():
                spec = probe.spec(name)
                if not spec.lower <= value <= spec.upper:
                    raise ConfigError(f"{where}.{name}: expected a value in [{spec.lower}, {spec.upper}] "
                                      f"({m}), got {value!r}")


def check_model_bounds(model: str, ranges, where: str) -> None:
    """``{parameter: [lo, hi]}`` of registry model ``model``: a parameter of it each, and
    lo < hi within the parameter's bounds."""
    if not isinstance(ranges, dict):
        raise ConfigError(f"{where}: expected a mapping of parameter: [lower, upper], got {ranges!r}")
    probe = _registry().build_model(model)
    for name, pair in ranges.items():
        if name not in probe.parameter_names():
            raise unknown_parameter(where, name, probe.parameter_names())
        spec = probe.spec(name)
        ok = isinstance(pair, (list, tuple)) and len(pair) == 2 and all(finite_number(v) for v in pair)
        if not ok or not spec.lower <= pair[0] < pair[1] <= spec.upper:
            raise ConfigError(f"{where}.{name}: expected [lower, upper] with lower < upper within "
                              f"[{spec.lower}, {spec.upper}], got {pair!r}")


def resolve_path(value: str | os.PathLike, base_dir: str | os.PathLike) -> Path:
    """``value`` with ``~`` expanded; a relative path is taken against ``base_dir`` (the config's
    :func:`config_base_dir`).

    Example:
        >>> str(resolve_path("data/curet", "/runs/configs"))
        '/runs/configs/data/curet'
        >>> str(resolve_path("/abs/curet", "/runs/configs"))
        '/abs/curet'
    """
    p = Path(value).expanduser()
    return p if p.is_absolute() else Path(base_dir) / p


def data_dir(value: str | os.PathLike | None, set_name: str) -> Path:
    """The folder of data set ``set_name``: ``value`` if given, else ``$TORCHSKIN_DATA/<set_name>``.

    Raises ``FileNotFoundError`` with a one-line message naming the path and where it
    came from (the argument or the variable) when the folder does not exist.
    """
    if value is not None:
        path, source = Path(value).expanduser(), "--data"
    else:
        root = os.environ.get(DATA_VARIABLE)
        if not root:
            raise FileNotFoundError(f"{set_name} data: no folder given; pass --data DIR or set {DATA_VARIABLE} "
                                    f"to the folder holding {set_name}/")
        path, source = Path(root).expanduser() / set_name, f"${DATA_VARIABLE}/{set_name}"
    if not path.is_dir():
        raise FileNotFoundError(f"{set_name} data: no such folder {path} (from {source}; pass --data DIR or set "
                                f"{DATA_VARIABLE} to the folder holding {set_name}/)")
    if path.name != set_name and (path / set_name).is_dir():
        raise ConfigError(f"{set_name} data: {path} (from {source}) holds a {set_name}/ folder; "
                          f"did you mean --data {path / set_name}?")
    return path
