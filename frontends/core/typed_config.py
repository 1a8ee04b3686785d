"""Strict YAML → dataclass loading shared by every config type.

Unknown keys, wrong types and impossible values fail at load with the file, the dotted key (once) and the
value named. Every number must be finite: NaN and infinities are refused here, for every config. Dataclasses
check signs and ranges in ``__post_init__`` by raising ``ValueError("key: why")`` (``check_number`` words
it); the loader prefixes the key's path unless the message already starts with it, so a key is named
once however deep it sits, and values are shown as plain numbers (never ``np.float64(...)``).
"""

from __future__ import annotations

import dataclasses
import math
import re
import types
import typing
from collections.abc import Iterable
from pathlib import Path
from typing import Any, TypeVar

import yaml

from vtloc.frontends.core.errors import ConfigError

T = TypeVar("T")


def _type_name(tp) -> str:
    return getattr(tp, "__name__", str(tp))


def _convert(value: Any, tp, where: str, source: str):
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        candidates = [a for a in args if a is not type(None)]
        if len(candidates) == 1:            # ``X | None``: X's own error names the element that is wrong
            return _convert(value, candidates[0], where, source)
        for arg in candidates:
            try:
                return _convert(value, arg, where, source)
            except ConfigError:
                continue
        raise ConfigError(f"{source}: {where}: value {fmt(value)} matches none of {[_type_name(a) for a in args]}")
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(f"{source}: {where}: {value!r} is not one of {list(args)}")
        return value
    if dataclasses.is_dataclass(tp):
        return _from_mapping(tp, value, where, source)
    if origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{source}: {where}: expected a list, got {type(value).__name__} {value!r}")
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise ConfigError(f"{source}: {where}: expected {len(args)} values, got {len(value)}")
            return tuple(_convert(v, a, f"{where}[{i}]", source) for i, (v, a) in enumerate(zip(value, args)))
        item = args[0] if args else Any
        out = [_convert(v, item, f"{where}[{i}]", source) for i, v in enumerate(value)]
        return tuple(out) if origin is tuple else out
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{source}: {where}: expected a mapping, got {type(value).__name__}")
        ktp, vtp = args if args else (Any, Any)
        return {_convert(k, ktp, where, source): _convert(v, vtp, f"{where}.{k}", source) for k, v in value.items()}
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{source}: {where}: expected a number, got {type(value).__name__} {value!r}")
        try:
            number = float(value)
        except OverflowError:
            number = math.inf
        if not math.isfinite(number):
            raise ConfigError(f"{source}: {where}: expected a finite number, got {fmt(value)}")
        return number
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{source}: {where}: expected an integer, got {type(value).__name__} {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{source}: {where}: expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{source}: {where}: expected a string, got {type(value).__name__} {value!r}")
        return value
    raise ConfigError(f"{source}: {where}: unsupported config type {tp}")


def _from_mapping(cls, data, where: str, source: str):
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: {where or '<top>'}: expected a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        prefix = f"{where}." if where else ""
        raise ConfigError(
            f"{source}: unknown key {prefix}{unknown[0]!s} (allowed: {', '.join(sorted(fields))})"
        )
    kwargs = {}
    for name, f in fields.items():
        key = f"{where}.{name}" if where else name
        if name in data:
            kwargs[name] = _convert(data[name], hints[name], key, source)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(f"{source}: missing required key {key}")
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (ValueError, TypeError, OverflowError) as exc:
        raise ConfigError(f"{source}: {_keyed(where, plain_numbers(str(exc)))}") from exc


_NUMPY_SCALAR = re.compile(r"np\.(?:float|int|uint|bool_?)\w*\(([^()]*)\)")


def plain_numbers(text: str) -> str:
    """``np.float64(130.0)`` -> ``130.0`` in a message (numpy 2 shows scalars with their type)."""
    return _NUMPY_SCALAR.sub(r"\1", text)


def _keyed(where: str, message: str) -> str:
    """``where`` + the message's own key, without naming a key twice: a dataclass that already words its
    message from its parent's key (``play.play_deg: ...`` inside ``play``) is not prefixed again."""
    if not where:
        return message
    key = message.split(":", 1)[0]
    last = re.sub(r"\[\d+\]$", "", where.rsplit(".", 1)[-1])
    parent = where.rsplit(".", 1)[0] if "." in where else ""
    if key == last or key.startswith(f"{last}.") or key.startswith(f"{last}["):
        return f"{parent}.{message}" if parent else message
    return f"{where}.{message}"


def fmt(value) -> str:
    """A value as a message shows it: plain numbers, lists for sequences."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(fmt(v) for v in value) + "]"
    try:
        number = float(value)
    except (TypeError, ValueError, OverflowError):
        return plain_numbers(repr(value))
    if number.is_integer() and abs(number) < 1e15 and not isinstance(value, float):
        return str(int(number))
    return repr(number)


def _interval(lo, hi, lo_open: bool, hi_open: bool) -> str:
    if lo == 0:
        sign = "positive" if lo_open else "non-negative"
        return sign if hi is None else f"{sign} and {'below' if hi_open else 'at most'} {hi:g}"
    if hi is None:
        return f"{'above' if lo_open else 'at least'} {lo:g}"
    if lo is None:
        return f"{'below' if hi_open else 'at most'} {hi:g}"
    return f"in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"


def check_number(obj, key: str, lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
                 hi_open: bool = False, label: str | None = None) -> None:
    """``obj.<key>`` (a number, or each number of a sequence) must be finite and inside the interval; else
    ``ValueError("<label or key>: must be ..., got <value>")``, which the loader turns into a ``ConfigError``
    naming the file and the key path."""
    value = getattr(obj, key)
    values = list(value) if isinstance(value, (list, tuple)) else [value]
    name = label or key
    for v in values:
        if v is None:
            continue
        bad = isinstance(v, bool) or (not isinstance(v, (int, float)) and not hasattr(v, "__float__"))
        try:
            x = float(v)
        except (TypeError, ValueError, OverflowError):
            bad, x = True, math.nan
        if bad or not math.isfinite(x):
            raise ValueError(f"{name}: must be a finite number, got {fmt(value)}")
        below = lo is not None and (x <= lo if lo_open else x < lo)
        above = hi is not None and (x >= hi if hi_open else x > hi)
        if below or above:
            raise ValueError(f"{name}: must be {_interval(lo, hi, lo_open, hi_open)}, got {fmt(value)}")


def check_numbers(obj, keys: Iterable[str], lo: float | None = None, hi: float | None = None, **kw) -> None:
    """``check_number`` for each key."""
    for key in keys:
        check_number(obj, key, lo, hi, **kw)


def from_dict(cls: type[T], data: dict, source: str = "<dict>", where: str = "") -> T:
    """Build dataclass ``cls`` from a plain mapping, strictly; ``where`` is its key path in a larger file."""
    return _from_mapping(cls, data, where, source)


def load_yaml(cls: type[T], path: str | Path) -> T:
    """Load dataclass ``cls`` from a YAML file, naming the file in every error."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read config: {exc.strerror}") from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}") from exc
    return _from_mapping(cls, data if data is not None else {}, "", str(path))


def to_dict(obj) -> dict:
    """Dataclass → plain dict/list tree (tuples become lists), for YAML, JSON or MCAP metadata."""

    def plain(v):
        if dataclasses.is_dataclass(v):
            return {f.name: plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        return v

    return plain(obj)


def config_dir() -> Path:
    """The installed ``configs/`` folder (the repository's, in an editable install)."""
    from importlib.resources import files

    return Path(str(files("vtloc.configs")))


def resolve_config(kind: str, name_or_path: str | Path) -> Path:
    """A config given by name (``configs/<kind>/<name>.yaml``) or by path."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.exists():
        if not p.exists():
            raise ConfigError(f"{p}: config file does not exist")
        return p
    candidate = config_dir() / kind / f"{name_or_path}.yaml"
    if not candidate.exists():
        known = sorted(q.stem for q in (config_dir() / kind).glob("*.yaml"))
        raise ConfigError(f"unknown {kind} config {str(name_or_path)!r} (known: {', '.join(known) or 'none'})")
    return candidate
