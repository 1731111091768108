"""Typed configuration: dataclass groups with defaults, overridable from YAML.

Each module defines its own config dataclass next to the code that uses it (the pipeline's
groups: :mod:`hybrid_vo.odometry.config`; a training recipe next to its loop); this module holds
the generic machinery. Values are checked when loaded: choices are ``Literal[...]`` fields,
fixed-length tuples have their length checked, and :func:`field` adds numeric bounds and
paths that must exist, so a misspelt value is refused (exit 2, the dotted key named) before
any work starts.

    cfg = load_config(PipelineConfig, "my.yaml", overrides={"pnp.ransac_px": 2.0})
"""
from __future__ import annotations

import dataclasses
import types
import typing
from pathlib import Path
from typing import Any, Sequence, TypeVar

from hybrid_vo.errors import InputError

C = TypeVar("C")


def _choices(tp: Any) -> tuple | None:
    return typing.get_args(tp) if typing.get_origin(tp) is typing.Literal else None


def _coerce(tp: Any, value: Any, where: str) -> Any:
    """``value`` as type ``tp`` (dataclass groups, Literal choices, fixed or variable-length
    tuples, Optional), or InputError naming ``where`` (the dotted key)."""
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise InputError(f"{where}: expected a mapping, got {value!r}")
        return from_dict(tp, value, where)
    choices = _choices(tp)
    if choices is not None:
        if value not in choices or isinstance(value, bool) != isinstance(choices[0], bool):
            raise InputError(f"{where}: must be one of {', '.join(repr(c) for c in choices)}, "
                             f"got {value!r}")
        return value
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise InputError(f"{where}: expected a list, got {value!r}")
        args = typing.get_args(tp)
        if origin is tuple and args and args[-1] is not Ellipsis:  # fixed length
            if len(value) != len(args):
                raise InputError(f"{where}: expected {len(args)} values, got {len(value)} ({list(value)!r})")
            return tuple(_coerce(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
        inner = args[0] if args else Any
        return origin(_coerce(inner, v, f"{where}[{i}]") for i, v in enumerate(value))
    if origin in (typing.Union, types.UnionType):
        if value is None:
            return None
        inner = [a for a in typing.get_args(tp) if a is not type(None)]
        return _coerce(inner[0], value, where) if len(inner) == 1 else value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if tp in (int, str, bool) and (not isinstance(value, tp) or (tp is int and isinstance(value, bool))):
        raise InputError(f"{where}: expected {tp.__name__}, got {value!r}")
    return value


def _check_field(f: dataclasses.Field, value: Any, where: str) -> None:
    """Range and path constraints of a field (``metadata``: ge, gt, le, lt on each number of the
    value; path="file" for a path that must exist when given)."""
    md = f.metadata
    nums = value if isinstance(value, (tuple, list)) else (value,)
    for v in nums:
        if not isinstance(v, (int, float)) or isinstance(v, bool):
            continue
        if v != v:  # NaN
            raise InputError(f"{where}: must be a number, got NaN")
        for key, ok, word in (("ge", lambda a, b: a >= b, ">="), ("gt", lambda a, b: a > b, ">"),
                              ("le", lambda a, b: a <= b, "<="), ("lt", lambda a, b: a < b, "<")):
            if key in md and not ok(v, md[key]):
                allowed = md.get("allow")
                if allowed is not None and v in allowed:
                    continue
                extra = f" (or {', '.join(map(str, allowed))})" if allowed else ""
                raise InputError(f"{where}: must be {word} {md[key]}{extra}, got {value!r}")
    if md.get("path") and value not in ("", None) and not Path(value).expanduser().exists():
        raise InputError(f"{where}: no such {md['path']}: {value}")


def field(default: Any = dataclasses.MISSING, *, default_factory: Any = dataclasses.MISSING,
          ge=None, gt=None, le=None, lt=None, allow: tuple | None = None, path: str | None = None):
    """``dataclasses.field`` with the constraints :func:`from_dict` checks at load time:
    numeric bounds (``ge``/``gt``/``le``/``lt``, each number of a tuple; ``allow``: values
    outside them that keep a special meaning, such as -1 = automatic) and ``path`` ("file")
    for a path that must exist when it is not empty."""
    md = {k: v for k, v in (("ge", ge), ("gt", gt), ("le", le), ("lt", lt), ("allow", allow),
                            ("path", path)) if v is not None}
    kw = {"metadata": md}
    if default is not dataclasses.MISSING:
        kw["default"] = default
    if default_factory is not dataclasses.MISSING:
        kw["default_factory"] = default_factory
    return dataclasses.field(**kw)


def from_dict(cls: type[C], data: dict, where: str = "config") -> C:
    """Build dataclass ``cls`` from a (nested) dict; unknown keys, values of the wrong type,
    unknown choices (``Literal``), tuples of the wrong length, values out of range and
    relations its ``__post_init__`` refuses (a ValueError) are an InputError naming the key."""
    hints = typing.get_type_hints(cls, include_extras=False)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = set(data) - set(fields)
    if unknown:
        raise InputError(f"{where}: unknown key(s) {sorted(unknown)}; known: {sorted(fields)}")
    kwargs = {}
    for k, v in data.items():
        kwargs[k] = _coerce(hints[k], v, f"{where}.{k}")
        _check_field(fields[k], kwargs[k], f"{where}.{k}")
    try:  # a group may check relations between its fields in __post_init__ (a ValueError)
        base = cls()
        return dataclasses.replace(base, **kwargs) if kwargs else base
    except InputError:
        raise
    except ValueError as exc:
        raise InputError(f"{where}: {exc}") from None


def validate(cfg: Any, where: str = "config") -> Any:
    """Check a config object built in Python (not loaded) as :func:`from_dict` checks a loaded
    one; returns it."""
    from_dict(type(cfg), to_dict_shallow(cfg), where)
    return cfg


def to_dict_shallow(cfg: Any) -> dict:
    return {f.name: (to_dict_shallow(getattr(cfg, f.name)) if dataclasses.is_dataclass(getattr(cfg, f.name))
                     else getattr(cfg, f.name)) for f in dataclasses.fields(cfg)}


def to_dict(cfg: Any) -> dict:
    return dataclasses.asdict(cfg)


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = v
    return out


def parse_overrides(items: Sequence[str] | None, option: str = "--set") -> dict:
    """``["key=value", ...]`` (dotted keys; values parsed as YAML) -> {key: value}, for
    :func:`load_config`'s overrides; an item without ``=`` is an InputError naming ``option``."""
    import yaml

    out = {}
    for it in items or []:
        if "=" not in it:
            raise InputError(f"{option} expects key=value (e.g. epochs=5), got {it!r}")
        k, v = it.split("=", 1)
        out[k.strip()] = yaml.safe_load(v)
    return out


def load_config(cls: type[C], yaml_path: str | Path | Sequence[str | Path] | None = None,
                overrides: dict[str, Any] | None = None) -> C:
    """Defaults of ``cls``, then the YAML file (or each of a sequence of files, in order), then
    dotted ``overrides`` ("a.b": value)."""
    import yaml

    data = to_dict(cls())
    paths = [] if yaml_path is None else [yaml_path] if isinstance(yaml_path, (str, Path)) else list(yaml_path)
    for p in paths:
        path = Path(p)
        if not path.is_file():
            raise InputError("config file not found", path)
        try:
            loaded = yaml.safe_load(path.read_text()) or {}
        except yaml.YAMLError as exc:
            raise InputError(f"malformed YAML: {exc}", path) from None
        if not isinstance(loaded, dict):
            raise InputError("top level must be a mapping", path)
        data = _merge(data, loaded)
    for dotted, value in (overrides or {}).items():
        node = data
        *parents, leaf = dotted.split(".")
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = value
    return from_dict(cls, data)


def save_config(cfg: Any, path: str | Path) -> None:
    """Write ``cfg`` as YAML that :func:`load_config` reads back to an equal config (atomic)."""
    import os

    import yaml

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(yaml.safe_dump(to_dict(cfg), sort_keys=False))
    os.replace(tmp, path)
