"""The declared schema of the config dataclasses, and the one validator that reads it.

A config field is declared once, where its dataclass declares it::

    l_r: float = param(0.5, ge=1e-3, le=1e3)
    B: float | None = param(None, ge=0.0, le=1e12)
    policy: str = param("divide", choices=("divide", "roam"))

The annotation gives the type (``float``, ``int``, ``bool``, ``str``, :data:`Points`, each
optionally ``| None``); :func:`param` records the range (``gt``/``ge``/``lt``/``le``), the
allowed strings (``choices``) and the unit in the field's ``metadata``. Floats are always
finite. Everything else reads the declarations: :func:`check_value` (type and range of one
value), :func:`coerce` (a TOML or JSON value into the field's type), :func:`validate_fields`
(every field of a config tree) and :func:`arg_type` (an argparse ``type=`` for a command-line
flag, with the same range and the same "allowed" text), and :class:`OneLineParser` reports a
bad flag of any command line in one line. Rules between fields (divisibility,
counts, derived quantities) are the config's own (``SimConfig.validate``).

This is the standard library on purpose: the configs stay frozen ``dataclasses`` (built with
``dataclasses.replace`` everywhere, hashed by ``SimConfig.digest``), and a declaration adds
only metadata, so ``dataclasses.asdict`` and the digest are exactly what they were.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import re
import types
import typing
from dataclasses import dataclass, field
from typing import Any, Iterator

#: Explicit (x, y) points, e.g. start centres or target positions.
Points = tuple[tuple[float, float], ...]

_KINDS = {float: "float", int: "int", bool: "bool", str: "str"}


class ConfigError(ValueError):
    """A configuration value outside what the model allows; ``key`` is its dotted config key,
    ``related`` the other keys of a rule between fields (so a CLI can name what set them)."""

    def __init__(self, message: str, key: str | None = None, related: tuple[str, ...] = ()):
        super().__init__(message)
        self.key = key
        self.related = tuple(related)


def short_repr(value: Any, limit: int = 160) -> str:
    """``repr(value)``, cut to about ``limit`` characters: a refused list of a million points is
    named in one short line, not in one of megabytes."""
    text = repr(value)
    if len(text) <= limit:
        return text
    size = f", {len(value)} items" if hasattr(value, "__len__") else ""
    return f"{text[:limit]}... ({len(text)} characters{size})"


@dataclass(frozen=True)
class Bounds:
    """What :func:`param` declares about a field (the type comes from the annotation)."""

    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    choices: tuple[str, ...] | None = None
    unit: str = ""
    unset: str = "derived"  # what None means, for a field that may be None
    text: str = ""  # the allowed values in words, where the kind says too little (a string's meaning)


@dataclass(frozen=True)
class Spec:
    """A field's whole declaration: its key, kind, whether None is allowed, and its bounds."""

    key: str
    kind: str  # "float", "int", "bool", "str", "points"
    optional: bool
    bounds: Bounds

    def allowed(self, scale: float = 1.0, unit: str | None = None) -> str:
        """The allowed values in words (``scale`` converts to a flag's unit, e.g. 100 for percent)."""
        b = self.bounds
        unit = b.unit if unit is None else unit
        if b.text:
            text = b.text
        elif b.choices is not None:
            text = "one of " + ", ".join(b.choices)
        elif self.kind == "bool":
            text = "true or false"
        elif self.kind == "str":
            text = "a string"
        elif self.kind == "points":
            text = "a list of [x, y] pairs of finite numbers"
        else:
            noun = "an integer" if self.kind == "int" else ("a percentage" if unit == "%" else "a finite number")
            lo = (b.gt, "(") if b.gt is not None else (b.ge, "[") if b.ge is not None else (None, "")
            hi = (b.lt, ")") if b.lt is not None else (b.le, "]") if b.le is not None else (None, "")
            fmt = _number_text if scale == 1 else (lambda x: _number_text(x * scale))  # noqa: E731
            if lo[0] is not None and hi[0] is not None:
                text = f"{noun} in {lo[1]}{fmt(lo[0])}, {fmt(hi[0])}{hi[1]}"
            elif lo[0] is not None:
                text = f"{noun} {'>' if lo[1] == '(' else '>='} {fmt(lo[0])}"
            elif hi[0] is not None:
                text = f"{noun} {'<' if hi[1] == ')' else '<='} {fmt(hi[0])}"
            else:
                text = noun
            if unit and unit != "%":
                text += f" ({unit})"
        if self.optional:
            text += f", or unset ({b.unset})"
        return text

    def in_range(self, value: Any) -> bool:
        b = self.bounds
        if b.choices is not None:
            return value in b.choices
        if self.kind not in ("float", "int"):
            return True
        return ((b.gt is None or value > b.gt) and (b.ge is None or value >= b.ge)
                and (b.lt is None or value < b.lt) and (b.le is None or value <= b.le))


def _number_text(x: float) -> str:
    if isinstance(x, int):
        return str(x)
    return str(int(x)) if x == int(x) and abs(x) < 1e7 else f"{x:g}"


def param(default: Any, *, gt: float | None = None, ge: float | None = None, lt: float | None = None,
          le: float | None = None, choices: tuple[str, ...] | None = None, unit: str = "",
          unset: str = "derived", text: str = "") -> Any:
    """A dataclass field with ``default`` and its declaration (see the module docstring).

    gt/ge/lt/le: the range of a number (floats are always finite as well); choices: the allowed
    strings; unit: shown after the range (e.g. "dB"); unset: what None means for an optional
    field; text: the allowed values in words, where the type says too little.
    """
    bounds = Bounds(gt, ge, lt, le, None if choices is None else tuple(choices), unit, unset, text)
    return field(default=default, metadata={"schema": bounds})


def _kind(annotation: Any) -> tuple[str, bool]:
    """(kind, optional) of a field's annotation."""
    optional = False
    if isinstance(annotation, types.UnionType) or typing.get_origin(annotation) is typing.Union:
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        optional = len(args) < len(typing.get_args(annotation))
        if len(args) != 1:
            raise TypeError(f"unsupported config annotation {annotation!r}")
        annotation = args[0]
    if annotation == Points:
        return "points", optional
    if annotation in _KINDS:
        return _KINDS[annotation], optional
    raise TypeError(f"unsupported config annotation {annotation!r}")


_SPECS: dict[type, dict[str, Spec | type]] = {}


def specs(cls: type, prefix: str = "") -> dict[str, Spec | type]:
    """Field name -> :class:`Spec` (a value field) or the sub-config's dataclass (a section)."""
    if not prefix and cls in _SPECS:
        return _SPECS[cls]
    hints = typing.get_type_hints(cls)
    out: dict[str, Spec | type] = {}
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        if dataclasses.is_dataclass(hint):
            out[f.name] = hint
            continue
        kind, optional = _kind(hint)
        bounds = f.metadata.get("schema", Bounds())
        out[f.name] = Spec(prefix + f.name, kind, optional, bounds)
    if not prefix:
        _SPECS[cls] = out
    return out


def iter_specs(cls: type, prefix: str = "") -> Iterator[Spec]:
    """Every value field of the config tree rooted at ``cls``, with dotted keys."""
    for name, spec in specs(cls).items():
        if isinstance(spec, Spec):
            yield dataclasses.replace(spec, key=prefix + name) if prefix else spec
        else:
            yield from iter_specs(spec, f"{prefix}{name}.")


def spec_of(cls: type, key: str) -> Spec:
    """The :class:`Spec` of the dotted ``key`` (e.g. ``"sensor.rs"``) of the config ``cls``."""
    head, _, rest = key.partition(".")
    spec = specs(cls)[head]
    if rest:
        return dataclasses.replace(spec_of(spec, rest), key=key)
    if not isinstance(spec, Spec):
        raise KeyError(f"{key} is a section, not a value")
    return spec


def _type_ok(kind: str, value: Any) -> bool:
    if kind == "float":
        return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if kind == "int":
        return isinstance(value, int) and not isinstance(value, bool)
    if kind == "bool":
        return isinstance(value, bool)
    if kind == "str":
        return isinstance(value, str)
    if kind == "points":
        return isinstance(value, (tuple, list)) and all(
            isinstance(p, (tuple, list)) and len(p) == 2 and all(_type_ok("float", c) for c in p) for p in value)
    raise AssertionError(kind)


def check_value(spec: Spec, value: Any) -> str | None:
    """None if ``value`` is allowed for ``spec``, else the one-line reason (key, allowed, got)."""
    if value is None and spec.optional:
        return None
    if not _type_ok(spec.kind, value) or not spec.in_range(value):
        return f"{spec.key} must be {spec.allowed()} (got {short_repr(value)})"
    return None


def coerce(spec: Spec, value: Any) -> Any:
    """A TOML/JSON ``value`` in the field's Python type (int -> float, lists -> tuples); the type
    is checked here, the range by :func:`validate_fields`. Raises :class:`ConfigError`."""
    if value is None and spec.optional:
        return None
    if not _type_ok(spec.kind, value):
        raise ConfigError(f"{spec.key} must be {spec.allowed()} (got {short_repr(value)})", spec.key)
    if spec.kind == "float":
        return float(value)
    if spec.kind == "points":
        return tuple((float(x), float(y)) for x, y in value)
    return value


def validate_fields(cfg: Any, prefix: str = "") -> None:
    """Raise :class:`ConfigError` for the first field of ``cfg`` (recursively) off its declaration."""
    for name, spec in specs(type(cfg)).items():
        value = getattr(cfg, name)
        if isinstance(spec, Spec):
            if prefix:
                spec = dataclasses.replace(spec, key=prefix + name)
            problem = check_value(spec, value)
            if problem:
                raise ConfigError(problem, spec.key)
        elif not isinstance(value, spec):
            raise ConfigError(f"{prefix}{name} must be a {spec.__name__} section (got {short_repr(value)})", prefix + name)
        else:
            validate_fields(value, f"{prefix}{name}.")


def arg_type(spec: Spec, *, scale: float = 1.0, unit: str | None = None,
             tighten: dict[str, float] | None = None):
    """An argparse ``type=`` for a flag setting ``spec``'s field: parses the flag's text, divides by
    ``scale`` (e.g. 100 for a flag in percent), and checks the declared range (``tighten``
    replaces bounds, e.g. ``{"ge": 2}``); the error names the allowed values in the flag's unit."""
    if tighten:
        spec = dataclasses.replace(spec, bounds=dataclasses.replace(spec.bounds, **tighten))
    allowed = spec.allowed(scale, unit)

    def parse(text: str):
        if spec.bounds.choices is not None or spec.kind == "str":
            value = text
        else:
            try:
                value = int(text) if spec.kind == "int" else float(text)
            except ValueError:
                noun = "an integer" if spec.kind == "int" else "a number"
                raise argparse.ArgumentTypeError(f"{text!r} is not {noun}; allowed: {allowed}") from None
            if spec.kind == "float":
                value = value / scale
        if not _type_ok(spec.kind, value) or not spec.in_range(value):
            raise argparse.ArgumentTypeError(f"{text!r} is out of range; allowed: {allowed}")
        return value

    parse.__name__ = spec.key  # argparse names the type in some messages
    return parse


#: A seed flag's values (``--seed`` of every command line): numpy's SeedSequence takes any integer >= 0,
#: and the summaries and trial logs keep it in a signed 64-bit column.
SEED_SPEC = Spec("seed", "int", False, Bounds(ge=0, le=2**63 - 1))


def count_arg(minimum: int = 1, maximum: int | None = 10**9, note: str = ""):
    """An argparse ``type=`` for a count flag (trials, seeds, rounds, workers): an integer in
    [minimum, maximum] (no upper bound for None), refused in the same words as a config field's
    flag; ``note`` follows the allowed values in the message (what 0 means, say)."""
    spec = Spec("count", "int", False, Bounds(ge=minimum, le=maximum))
    if note:
        spec = dataclasses.replace(spec, bounds=dataclasses.replace(spec.bounds, text=spec.allowed() + note))
    return arg_type(spec)


class OneLineParser(argparse.ArgumentParser):
    """argparse whose errors are one stderr line naming the problem (no usage block), exit 2.

    Every command line of the project (``python -m swarmsim...`` and ``benchmarks/``) parses with
    it; :meth:`one_line` is where a command rewrites its messages (e.g. to list its commands).
    """

    def one_line(self, message: str) -> str:
        message = " ".join(message.split())
        flag = re.match(r"argument (--[\w-]+)(?:/\S+)?: expected one argument$", message)
        if flag:  # argparse takes a value that starts with '-' (a negative number, say) for a flag
            message += f"; allowed: a value after it, one that starts with '-' as {flag.group(1)}=VALUE"
        return message

    def error(self, message: str):  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {self.one_line(message)}\n")


def describe(cls: type) -> list[str]:
    """One line per field: ``key  type  allowed  (default)`` (``python -m swarmsim.config``)."""
    defaults = dataclasses.asdict(cls())
    lines = []
    for spec in iter_specs(cls):
        value: Any = defaults
        for part in spec.key.split("."):
            value = value[part]
        kind = spec.kind + (" | None" if spec.optional else "")
        lines.append(f"{spec.key:28s} {kind:14s} {spec.allowed():52s} default {value!r}")
    return lines
