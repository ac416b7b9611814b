"""Validation of user files (platform and mission YAML) before any JAX runs.

Every problem is reported as a :class:`ConfigError` naming the file, the key path inside
it (``stages[2].costs.ee_pos.weight``) and what was expected, e.g.::

    ConfigError: missions/foo.yaml: stages[1].duration_s: expected a multiple of dt = 0.02 s, got 0.25
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any


class ConfigError(ValueError):
    """A user file is invalid. ``str(err)`` is ``"<file>: <key path>: <message>"``."""

    def __init__(self, file: str | Path | None, path: str, message: str):
        self.file = str(file) if file is not None else "<input>"
        self.path = path or "<root>"
        self.message = message
        super().__init__(f"{self.file}: {self.path}: {message}")


def bundled_yaml_files(folder: Path) -> dict[str, Path]:
    """The YAML files shipped in ``folder``, by name (file stem)."""
    return {p.stem: p for p in sorted(folder.glob("*.yaml"))}


def resolve_file(name: str | Path, bundled: dict[str, Path], suffixes: Sequence[str] | None = None) -> Path | None:
    """A bundled file by name, else an existing path (with one of ``suffixes`` if given), else None."""
    if isinstance(name, str) and name in bundled:
        return bundled[name]
    path = Path(name)
    if path.exists() and (suffixes is None or path.suffix in suffixes):
        return path
    return None


def load_yaml(file: str | Path) -> Any:
    """Read a YAML file, turning I/O and syntax problems into ConfigError."""
    import yaml

    file = Path(file)
    try:
        text = file.read_text()
    except OSError as err:
        raise ConfigError(file, "", f"cannot read file ({err.strerror})") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else "?"
        raise ConfigError(file, "", f"invalid YAML at {where}: {getattr(err, 'problem', err)}") from None


class Node:
    """A value inside a user file together with its file and key path, for messages."""

    def __init__(self, value: Any, file: str | Path | None, path: str = ""):
        self.value = value
        self.file = file
        self.path = path

    def error(self, message: str) -> ConfigError:
        return ConfigError(self.file, self.path, message)

    def child(self, key: str | int) -> Node:
        if isinstance(key, int):
            path = f"{self.path}[{key}]"
        else:
            path = f"{self.path}.{key}" if self.path else key
        return Node(self.value[key], self.file, path)

    # -- structure -----------------------------------------------------------------------
    def mapping(self, required: Sequence[str] = (), optional: Sequence[str] = ()) -> dict[str, Node]:
        """Check this is a mapping with exactly the allowed keys; return its children."""
        if not isinstance(self.value, Mapping):
            raise self.error(f"expected a mapping, got {_describe(self.value)}")
        allowed = list(required) + list(optional)
        for key in self.value:
            if not isinstance(key, str):
                raise self.error(f"keys must be strings, got {key!r}")
            if allowed and key not in allowed:
                raise ConfigError(self.file, self._key_path(key), f"unknown key; allowed keys: {', '.join(allowed)}")
        for key in required:
            if key not in self.value:
                raise self.error(f"missing required key '{key}'")
        return {key: self.child(key) for key in self.value}

    def _key_path(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def items(self) -> list[tuple[str, Node]]:
        if not isinstance(self.value, Mapping):
            raise self.error(f"expected a mapping, got {_describe(self.value)}")
        return [(str(k), self.child(k)) for k in self.value]

    def sequence(self, min_len: int = 0) -> list[Node]:
        if not isinstance(self.value, list):
            raise self.error(f"expected a list, got {_describe(self.value)}")
        if len(self.value) < min_len:
            raise self.error(f"expected at least {min_len} entries, got {len(self.value)}")
        return [self.child(i) for i in range(len(self.value))]

    # -- scalars -------------------------------------------------------------------------
    def string(self, choices: Sequence[str] | None = None) -> str:
        if not isinstance(self.value, str):
            raise self.error(f"expected a string, got {_describe(self.value)}")
        if choices is not None and self.value not in choices:
            raise self.error(f"expected one of {', '.join(map(repr, choices))}, got {self.value!r}")
        return self.value

    def choice(self, kind):
        """A member of the string enum ``kind`` (see :mod:`borinot_jax._choices`)."""
        return kind(self.string(tuple(k.value for k in kind)))

    def number(self, *, min: float | None = None, max: float | None = None, positive: bool = False) -> float:
        v = self.value
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.error(f"expected a number, got {_describe(v)}")
        v = float(v)
        if not math.isfinite(v):
            raise self.error(f"expected a finite number, got {v}")
        if positive and v <= 0:
            raise self.error(f"expected a positive number, got {v:g}")
        if min is not None and v < min:
            raise self.error(f"expected a number >= {min:g}, got {v:g}")
        if max is not None and v > max:
            raise self.error(f"expected a number <= {max:g}, got {v:g}")
        return v

    def integer(self, *, min: int | None = None) -> int:
        v = self.value
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.error(f"expected an integer, got {_describe(v)}")
        if min is not None and v < min:
            raise self.error(f"expected an integer >= {min}, got {v}")
        return v

    def boolean(self) -> bool:
        if not isinstance(self.value, bool):
            raise self.error(f"expected true or false, got {_describe(self.value)}")
        return self.value

    def vector(self, length: int | None = None) -> tuple[float, ...]:
        """A list of finite numbers (optionally of a fixed length)."""
        if not isinstance(self.value, list):
            raise self.error(f"expected a list of {length if length else ''} numbers, got {_describe(self.value)}".replace("  ", " "))
        if length is not None and len(self.value) != length:
            raise self.error(f"expected {length} numbers, got {len(self.value)}")
        return tuple(self.child(i).number() for i in range(len(self.value)))


def _describe(v: Any) -> str:
    if v is None:
        return "nothing (null)"
    if isinstance(v, bool):
        return f"a boolean ({v})"
    if isinstance(v, (int, float)):
        return f"a number ({v})"
    if isinstance(v, str):
        return f"a string ({v!r})"
    if isinstance(v, list):
        return f"a list of {len(v)}"
    if isinstance(v, Mapping):
        return "a mapping"
    return type(v).__name__
