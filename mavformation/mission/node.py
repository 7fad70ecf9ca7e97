"""One mapping of a mission's YAML, read field by field: :class:`_Node` knows its path for
error messages and checks each value's kind and range; and the YAML loader that refuses a
key given twice.

Imports the typed model (:mod:`.spec`) only.
"""
from __future__ import annotations

import math
import re
from typing import Any, TypeVar

import yaml

from .spec import MAX_MAGNITUDE, MissionError


_Name = TypeVar("_Name", bound=str)


class _Node:
    """A view of one mapping in the YAML, knowing its path for error messages."""

    def __init__(self, source: str, path: str, data: Any):
        self.source, self.path = source, path
        if not isinstance(data, dict):
            raise MissionError(source, path, f"expected a mapping, got {_kind(data)}")
        self.data = data
        self.used: set[str] = set()

    def _field(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def error(self, key: str, message: str) -> MissionError:
        return MissionError(self.source, self._field(key), message)

    def has(self, key: str) -> bool:
        return key in self.data and self.data[key] is not None

    def raw(self, key: str, default: Any = ...) -> Any:
        self.used.add(key)
        if key not in self.data or self.data[key] is None:
            if default is ...:
                raise self.error(key, "missing; this field is required")
            return default
        return self.data[key]

    def number(self, key: str, default: Any = ..., *, lo: float | None = None,
               hi: float | None = None, lo_open: bool = False) -> float:
        value = self.raw(key, default)
        if isinstance(value, str) and _EXPONENT.match(value):
            value = float(value)  # YAML 1.1 reads 3e6 as text; YAML 1.2 and people read a number
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not _finite(value):
            raise self.error(key, f"expected a number, got {_short(value)}")
        if abs(value) > MAX_MAGNITUDE:
            raise self.error(key, f"expected a number of at most {MAX_MAGNITUDE:g} in size, got {_short(value)}")
        if lo is not None and (value < lo or (lo_open and value == lo)):
            raise self.error(key, f"expected a number {'>' if lo_open else '>='} {lo:g}, got {_short(value)}")
        if hi is not None and value > hi:
            raise self.error(key, f"expected a number <= {hi:g}, got {_short(value)}")
        return float(value)

    def optional_number(self, key: str, *, lo: float | None = None, hi: float | None = None,
                        lo_open: bool = False) -> float | None:
        """A number that may be left out (None), checked like :meth:`number` when given."""
        if not self.has(key):
            self.used.add(key)
            return None
        return self.number(key, lo=lo, hi=hi, lo_open=lo_open)

    def integer(self, key: str, default: Any = ..., *, lo: int | None = None, hi: int | None = None) -> int:
        value = self.raw(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"expected a whole number, got {_short(value)}")
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise self.error(key, f"expected a whole number from {lo} to {hi}, got {value}")
        return value

    def choice(self, key: str, choices: tuple[_Name, ...], default: Any = ...) -> _Name:
        """One of ``choices``, returned as the choice itself (typed as the Literal it comes from)."""
        value = self.raw(key, default)
        for name in choices:
            if isinstance(value, str) and value == name:
                return name
        raise self.error(key, f"expected one of {', '.join(choices)}, got {_short(value)}")

    def boolean(self, key: str, default: Any = ...) -> bool:
        value = self.raw(key, default)
        if not isinstance(value, bool):
            raise self.error(key, f"expected true or false, got {_short(value)}")
        return value

    def string(self, key: str, default: Any = ...) -> str:
        value = self.raw(key, default)
        if not isinstance(value, str) or not value or len(value) > 200 or "\n" in value:
            raise self.error(key, f"expected a non-empty string on one line, got {_short(value)}")
        return value

    def child(self, key: str, default: Any = ...) -> "_Node":
        """A section: required, or ``default`` (a mapping) when left out."""
        return _Node(self.source, self._field(key), self.raw(key, default))

    def optional_child(self, key: str) -> "_Node | None":
        """A section that may be left out (None)."""
        value = self.raw(key, None)
        return None if value is None else _Node(self.source, self._field(key), value)

    def items(self, key: str, default: Any = ...) -> list[tuple[str, Any]]:
        value = self.raw(key, default)
        if not isinstance(value, list) or not value:
            raise self.error(key, f"expected a non-empty list, got {_kind(value)}")
        return [(f"{self._field(key)}[{i}]", item) for i, item in enumerate(value)]

    def done(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            raise self.error(unknown[0], f"unknown field; expected one of {', '.join(sorted(self.used))}")


def _kind(value: Any) -> str:
    return {dict: "a mapping", list: "a list", str: "a string", type(None): "nothing"}.get(
        type(value), _short(value))


def _short(value: Any, limit: int = 40) -> str:
    """``repr`` on one line, cut short: a 400-digit number or a 1 MB string fits an error line."""
    text = repr(value)
    text = text if len(text) <= limit else text[:limit] + f"... ({len(text)} characters)"
    return text.replace("\n", "\\n")


_EXPONENT = re.compile(r"^[-+]?[0-9]+[eE][-+]?[0-9]+$")


def _finite(value: float) -> bool:
    """Finite as a float: a 400-digit integer is not (float() overflows)."""
    try:
        return math.isfinite(float(value))
    except OverflowError:
        return False


class _UniqueKeyLoader(yaml.SafeLoader):
    """safe_load, but a key given twice in one mapping is an error, not the last one winning."""


def _mapping_without_duplicates(loader: yaml.SafeLoader, node: yaml.MappingNode,
                                deep: bool = False) -> dict[Any, Any]:
    loader.flatten_mapping(node)
    seen: set[Any] = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        try:
            duplicate = key in seen
        except TypeError:  # a list or mapping as a key
            raise yaml.constructor.ConstructorError(None, None, f"unhashable key {_short(key)}",
                                                    key_node.start_mark) from None
        if duplicate:
            raise yaml.constructor.ConstructorError(None, None, f"key {_short(key)} given twice",
                                                    key_node.start_mark)
        seen.add(key)
    return loader.construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _mapping_without_duplicates)
