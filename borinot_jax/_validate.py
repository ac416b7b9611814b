"""Validation of user files (platform and mission YAML) before any JAX runs.

Every problem is reported as a :class:`ConfigError` naming the file, the key path inside
it (``stages[2].costs.ee_pos.weight``) and what was expected, e.g.::

    ConfigError: missions/foo.yaml: stages[1].duration_s: expected a multiple of dt = 0.02 s, got 0.25
"""

from __future__ import annotations

import difflib
import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any


#: Size limits of a mission file (checked in ``missions.schema``; here so that the command line
#: reads them without importing the missions package): at most 100 000 running nodes
#: (2000 s at dt_s = 0.02) and ``solver.max_iter`` <= 10 000.
MAX_RUNNING_NODES = 100_000
MAX_ITERATIONS = 10_000


class InsufficientMemoryError(MemoryError):
    """A solve would not fit in the device's memory (raised before any compile, with the
    numbers: :mod:`borinot_jax.solvers.memory`)."""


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


def did_you_mean(word: object, options: Sequence[str]) -> str:
    """``" (did you mean 'x'?)"`` for the closest of ``options`` to ``word``, else ``""``."""
    if not isinstance(word, str):
        return ""
    close = difflib.get_close_matches(word, list(options), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


class _DuplicateKey(Exception):
    def __init__(self, path: str, where: str, first: str):
        super().__init__(path)
        self.path, self.where, self.first = path, where, first


def _safe_loader():
    """A ``yaml.SafeLoader`` subclass that refuses duplicate mapping keys (YAML would keep the last)."""
    import yaml

    class UniqueKeySafeLoader(yaml.SafeLoader):
        def get_single_data(self):
            node = self.get_single_node()
            if node is None:
                return None
            self._check_unique(node, "", set())
            return self.construct_document(node)

        def _check_unique(self, node, path: str, seen: set[int]) -> None:
            if id(node) in seen:  # an alias: checked where it was defined
                return
            seen.add(id(node))
            if isinstance(node, yaml.MappingNode):
                first: dict[str, str] = {}
                for key, value in node.value:
                    if key.tag == "tag:yaml.org,2002:merge":
                        continue  # '<<: *anchor' keys may be overridden, that is their purpose
                    name = key.value if isinstance(key, yaml.ScalarNode) else None
                    child = (f"{path}.{name}" if path else str(name)) if name is not None else path
                    if name is not None:
                        mark = key.start_mark
                        where = f"line {mark.line + 1}, column {mark.column + 1}"
                        if name in first:
                            raise _DuplicateKey(child, where, first[name])
                        first[name] = where
                    self._check_unique(value, child, seen)
            elif isinstance(node, yaml.SequenceNode):
                for i, item in enumerate(node.value):
                    self._check_unique(item, f"{path}[{i}]", seen)

    return UniqueKeySafeLoader


def load_yaml(file: str | Path) -> Any:
    """Read a YAML file (UTF-8), turning I/O, encoding and syntax problems and duplicate
    mapping keys into ConfigError."""
    import yaml

    file = Path(file)
    try:
        raw = file.read_bytes()
    except OSError as err:
        raise ConfigError(file, "", f"cannot read file ({err.strerror})") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        line = raw[: err.start].count(b"\n") + 1
        raise ConfigError(file, "", f"expected UTF-8 text, got byte 0x{raw[err.start]:02x} at byte offset {err.start} "
                                    f"(line {line}) that is not valid UTF-8; save the file as UTF-8") from None
    try:
        return yaml.load(text, Loader=_safe_loader())  # noqa: S506 (a SafeLoader subclass)
    except _DuplicateKey as err:
        raise ConfigError(file, err.path, f"duplicate key at {err.where} (first at {err.first}); "
                                          "each key may appear once in a mapping") from None
    except yaml.reader.ReaderError as err:  # a control character (NUL, ...) in the text
        raise ConfigError(file, "", f"invalid YAML: character {err.character!r} at offset {err.position} "
                                    "is not allowed (control characters)") from None
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else "?"
        problem = " ".join(str(getattr(err, "problem", None) or err).split())  # one line
        raise ConfigError(file, "", f"invalid YAML at {where}: {problem}") from None


# YAML 1.1 (PyYAML) reads a float only with a '.' in it: '2e-2' and '1e6' are strings.
_NUMBER_LIKE = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")


def yaml11_number(value: Any) -> float | None:
    """The number a string like ``'2e-2'`` spells (a string in YAML 1.1), else None."""
    if isinstance(value, str) and _NUMBER_LIKE.match(value.strip()):
        return float(value)
    return None


def _yaml11_hint(value: str) -> str:
    """Why a number-like string is a string, and how to write the number.

    ``'2e-2'`` -> ``"'2e-2' is a string in YAML 1.1: write 2.0e-2 or 0.02"``: YAML 1.1 floats
    need a '.' in the mantissa and a sign in the exponent (``1.0e6`` is a string too).
    """
    text = value.strip()
    mantissa, e, exponent = text.lower().partition("e")
    if not e:
        return f"{value!r} is quoted: write it without quotes"
    if exponent[:1] not in "+-":
        exponent = "+" + exponent
    dotted = f"{mantissa if '.' in mantissa else mantissa + '.0'}e{exponent}"
    plain = repr(float(text))
    plain = plain[:-2] if plain.endswith(".0") else plain
    alternatives = dotted if "e" in plain else f"{dotted} or {plain}"
    return f"{value!r} is a string in YAML 1.1: write {alternatives}"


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
        allowed = list(dict.fromkeys(list(required) + list(optional)))
        for key in self.value:
            if not isinstance(key, str):
                raise self.error(f"keys must be strings, got {key!r}")
            if allowed and key not in allowed:
                raise ConfigError(self.file, self._key_path(key),
                                  f"unknown key{did_you_mean(key, allowed)}; allowed keys: {', '.join(allowed)}")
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
            raise self.error(f"expected one of {', '.join(map(repr, choices))}, got {self.value!r}"
                             f"{did_you_mean(self.value, choices)}")
        return self.value

    def choice(self, kind):
        """A member of the string enum ``kind`` (see :mod:`borinot_jax._choices`)."""
        return kind(self.string(tuple(k.value for k in kind)))

    def number(self, *, min: float | None = None, max: float | None = None, positive: bool = False) -> float:
        v = self.value
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            if yaml11_number(v) is not None:
                raise self.error(f"expected a number, got a string: {_yaml11_hint(v)}")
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

    def integer(self, *, min: int | None = None, max: int | None = None) -> int:
        v = self.value
        if min is not None and max is not None:
            expected = f"expected an integer from {min} to {max}"
        else:
            expected = "expected an integer" + (f" >= {min}" if min is not None else "") + (f" <= {max}" if max is not None else "")
        if isinstance(v, bool) or not isinstance(v, int):
            f = float(v) if isinstance(v, float) else yaml11_number(v)
            if f is not None and ((max is not None and f > max) or (min is not None and f < min)):
                raise self.error(f"{expected}, got {v!r} ({f:g})" if isinstance(v, str) else f"{expected}, got {f:g}")
            if isinstance(v, str) and f is not None:
                raise self.error(f"expected an integer, got a string: {_yaml11_hint(v)}")
            raise self.error(f"expected an integer, got {_describe(v)}")
        if (min is not None and v < min) or (max is not None and v > max):
            raise self.error(f"{expected}, got {v}")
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
