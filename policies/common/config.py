"""Typed, frozen, validated option sets (a learner's hyperparameters, a training run's limits).

A config is a frozen dataclass whose fields are declared with :func:`option`: a default, what the
value means (with its unit), and what it accepts.  Building one validates every field and raises
:class:`ConfigError`, one line naming the field and what it accepts; ``to_dict`` / ``from_dict``
are the JSON form (``from_dict`` validates too and names an unknown key).
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, TypeVar

from uav_twin.twin.model.errors import UavTwinError

C = TypeVar("C", bound="Config")


class ConfigError(UavTwinError):
    """A config value is out of range or of the wrong kind, or a key is unknown: ``field``
    names it, ``problem`` says what is wrong (``str()``: both, one line)."""

    def __init__(self, field: str, problem: str):
        self.field, self.problem = field, problem
        super().__init__(f"{field}: {problem}")

    @classmethod
    def expected(cls, field: str, accepts: str, got: object) -> ConfigError:
        return cls(field, f"expected {accepts}, got {got!r}")

    def renamed(self, name: str) -> ConfigError:
        """The same problem under another name (e.g. the CLI flag that set the field)."""
        return ConfigError(name, self.problem)


@dataclass(frozen=True)
class Check:
    """What a field accepts: a phrase for the error message and the test."""

    accepts: str
    ok: Callable[[Any], bool]


def at_least(lo: float, what: str = "a number") -> Check:
    return Check(f"{what} >= {lo:g}", lambda v: v >= lo)


def above(lo: float, what: str = "a number") -> Check:
    return Check(f"{what} > {lo:g}", lambda v: v > lo)


def within(lo: float, hi: float, what: str = "a number") -> Check:
    return Check(f"{what} in [{lo:g}, {hi:g}]", lambda v: lo <= v <= hi)


def one_of(*names: str) -> Check:
    return Check("one of " + ", ".join(names), lambda v: v in names)


def option(default: Any, doc: str, check: Check | None = None) -> Any:
    """A config field: ``default``, ``doc`` (meaning and unit), ``check`` (what it accepts)."""
    return dataclasses.field(default=default, metadata={"doc": doc, "check": check})


def redefault(cls: type, name: str, default: Any) -> Any:
    """Field ``name`` of config class ``cls`` (its doc and check) with another default, for a
    config that extends ``cls``."""
    f = {f.name: f for f in dataclasses.fields(cls)}[name]
    return dataclasses.field(default=default, metadata=f.metadata)


def choices(f: dataclasses.Field) -> tuple[str, ...] | None:
    """The names a string field accepts (from its :func:`one_of` check), else None."""
    check = f.metadata.get("check")
    if check is None or not check.accepts.startswith("one of "):
        return None
    return tuple(check.accepts[len("one of ") :].split(", "))


def _coerce(name: str, hint: Any, value: Any) -> Any:
    """``value`` as the field's type (ints pass as floats, lists as tuples), or ConfigError."""
    args = typing.get_args(hint)
    if isinstance(hint, types.UnionType) and type(None) in args:  # X | None
        return None if value is None else _coerce(name, args[0], value)
    if hint is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError.expected(name, "true or false", value)
    if hint is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise ConfigError.expected(name, "an integer", value)
    if hint is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        raise ConfigError.expected(name, "a number", value)
    if hint is str:
        if isinstance(value, str):
            return value
        raise ConfigError.expected(name, "a name", value)
    if typing.get_origin(hint) is tuple:  # tuple[int, ...]: positive integers
        ok = isinstance(value, (list, tuple)) and len(value) > 0
        if ok and all(isinstance(v, int) and not isinstance(v, bool) and v >= 1 for v in value):
            return tuple(value)
        raise ConfigError.expected(name, "a non-empty list of integers >= 1", value)
    raise TypeError(f"{name}: unsupported config type {hint!r}")


@dataclass(frozen=True)
class Config:
    """Base of every config: validation on construction, the JSON form."""

    NAME: ClassVar[str] = "config"

    def __post_init__(self) -> None:
        hints = typing.get_type_hints(type(self))
        for f in dataclasses.fields(self):
            value = _coerce(f.name, hints[f.name], getattr(self, f.name))
            check: Check | None = f.metadata.get("check")
            if check is not None and value is not None and not check.ok(value):
                raise ConfigError.expected(f.name, check.accepts, value)
            object.__setattr__(self, f.name, value)

    def to_dict(self) -> dict[str, Any]:
        """Every field, JSON-ready (tuples as lists)."""
        out = dataclasses.asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in out.items()}

    @classmethod
    def from_dict(cls: type[C], data: Mapping[str, Any]) -> C:
        """A validated config from ``data``; absent keys take the defaults, unknown keys are errors."""
        names = [f.name for f in dataclasses.fields(cls)]
        for key in data:
            if key not in names:
                raise ConfigError(str(key), f"not an option of {cls.NAME} (its options: {', '.join(names)})")
        return cls(**dict(data))

    def replace(self: C, **changes: Any) -> C:
        """A validated copy with ``changes``."""
        return dataclasses.replace(self, **changes)


def flatten(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """A nested dict as ``{"section.key": value}`` (e.g. ``Scenario.to_dict()``'s fields)."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, Mapping):
            out.update(flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out
