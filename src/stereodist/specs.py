"""One parser for every ``KIND:key=value`` spec (``--source``, fault lists, target options).

A spec kind declares its options as typed, range-checked :class:`Field` objects; the
same declarations parse the text, produce the ``--help`` listing and word every error
in one format::

    --source sim: n_frames='abc' is not an integer (expected n_frames=INT >= 1)

Grammar of a spec (``KIND`` then ``:`` then comma-separated items)::

    KIND[:ITEM,ITEM,...]     ITEM = VALUE (positional) | KEY=VALUE (option)

Items are split on commas outside single or double quotes (the quotes are removed); a
quoted item is always positional, so a path may contain ``=`` or ``,`` when quoted.

Field types (the values a user may type):

======== ====================================================================
``int``   decimal integer, optional bounds (``n_frames=INT >= 1``)
``float`` finite decimal number, optional bounds (``fps=FLOAT > 0``)
``bool``  exactly ``true/false/yes/no/1/0`` (any case); anything else is an error
``choice`` one of a fixed set of words (``effects=default|none``)
``path``  a file or folder path; ``must_exist`` checks it exists
``text``  any non-empty text (``faults=...``, checked by the kind itself)
======== ====================================================================

SYNOPSIS
    >>> kind = SpecKind("demo", (Int("n", ge=1, default=3), Bool("fast")), help="a demo")
    >>> kind.parse("demo:n=5,fast=yes", where="--thing")
    Spec(kind='demo', positional=(), options={'n': 5, 'fast': True})
    >>> kind.parse("demo:n=x", where="--thing")
    Traceback (most recent call last):
    ...
    stereodist.errors.InputError: --thing demo: n='x' is not an integer (expected n=INT >= 1)
    >>> kind.usage()
    'demo[:n=INT>=1,fast=BOOL]'

Target kinds that want ``key=value`` options can declare a :class:`SpecKind` and call
:meth:`SpecKind.parse_items` on the part after their own ``KIND:ARG`` syntax.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path as _Path
from typing import Any

from stereodist.errors import InputError

__all__ = [
    "Bool",
    "Choice",
    "Field",
    "Float",
    "Int",
    "PathField",
    "Spec",
    "SpecKind",
    "Text",
    "parse_bool",
    "split_items",
]

_TRUE = ("true", "yes", "1")
_FALSE = ("false", "no", "0")


def parse_bool(text: str) -> bool:
    """``true/yes/1`` -> True, ``false/no/0`` -> False (any case); ValueError otherwise.

    >>> parse_bool("Yes"), parse_bool("0")
    (True, False)
    """
    low = text.strip().lower()
    if low in _TRUE:
        return True
    if low in _FALSE:
        return False
    raise ValueError(text)


def split_items(text: str) -> list[tuple[str, bool]]:
    """Split ``a,b`` on commas outside quotes: ``[(item, was_quoted)]``, quotes removed.

    >>> split_items("'L/*.png',R/*.png")
    [('L/*.png', True), ('R/*.png', False)]

    Raises InputError on an unbalanced quote.
    """
    items: list[tuple[str, bool]] = []
    cur: list[str] = []
    quoted = False
    quote: str | None = None
    for ch in text:
        if quote:
            if ch == quote:
                quote = None
            else:
                cur.append(ch)
        elif ch in "'\"":
            quote = ch
            quoted = True
        elif ch == ",":
            items.append(("".join(cur).strip(), quoted))
            cur, quoted = [], False
        else:
            cur.append(ch)
    if quote:
        raise InputError(f"unbalanced quote {quote} in {text!r}")
    items.append(("".join(cur).strip(), quoted))
    return items


@dataclass(frozen=True)
class Field:
    """One typed option ``name=VALUE`` of a spec kind (use the typed constructors).

    ARGUMENTS
        name: the key. kind: ``int|float|bool|choice|path|text``. default: value when
        absent (None: not passed on). help: one line for ``--help``. ge, gt, le: bounds
        (numbers). choices: the allowed words (choice). must_exist: a path must exist.
        convert: applied to the parsed value (e.g. load a rig file); an InputError or
        ValueError it raises becomes this field's error.
    """

    name: str
    kind: str
    default: Any = None
    help: str = ""
    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    choices: tuple[str, ...] = ()
    must_exist: bool = False
    convert: Callable[[Any], Any] | None = None

    def __post_init__(self) -> None:
        if self.kind not in ("int", "float", "bool", "choice", "path", "text"):
            raise ValueError(f"field {self.name}: unknown kind {self.kind!r}")
        if self.kind == "choice" and not self.choices:
            raise ValueError(f"field {self.name}: a choice needs choices")

    # -- text for help and errors --------------------------------------------------------
    def bounds(self) -> str:
        parts = []
        if self.gt is not None:
            parts.append(f"> {self.gt:g}")
        if self.ge is not None:
            parts.append(f">= {self.ge:g}")
        if self.le is not None:
            parts.append(f"<= {self.le:g}")
        return " and ".join(parts)

    def value_form(self, *, compact: bool = False) -> str:
        """``INT >= 1``, ``FLOAT > 0``, ``BOOL``, ``default|none``, ``PATH``, ``TEXT``."""
        if self.kind == "choice":
            return "|".join(self.choices)
        form = {"int": "INT", "float": "FLOAT", "bool": "BOOL", "path": "PATH", "text": "TEXT"}[
            self.kind
        ]
        b = self.bounds()
        if b:
            form = f"{form}{b.replace(' ', '')}" if compact else f"{form} {b}"
        return form

    def expected(self) -> str:
        return f"{self.name}={self.value_form()}"

    # -- parsing --------------------------------------------------------------------------
    def parse(self, text: str, *, where: str) -> Any:
        """The typed value of ``text`` or InputError ``{where}: {name}='{text}' is ...``."""

        def fail(problem: str) -> InputError:
            return InputError(
                f"{where}: {self.name}={text!r} {problem} (expected {self.expected()})"
            )

        raw = text.strip()
        if not raw:
            raise fail("is empty")
        value: Any
        if self.kind == "int":
            try:
                value = int(raw, 10)
            except ValueError:
                raise fail("is not an integer") from None
        elif self.kind == "float":
            try:
                value = float(raw)
            except ValueError:
                raise fail("is not a number") from None
            if not math.isfinite(value):
                raise fail("is not a finite number")
        elif self.kind == "bool":
            try:
                value = parse_bool(raw)
            except ValueError:
                raise fail("is not true/false/yes/no/1/0") from None
        elif self.kind == "choice":
            if raw.lower() not in self.choices:
                raise fail("is not one of " + ", ".join(self.choices))
            value = raw.lower()
        elif self.kind == "path":
            if self.must_exist and not _Path(raw).exists():
                raise fail("does not exist")
            value = raw
        else:
            value = raw
        if self.kind in ("int", "float"):
            if (
                (self.gt is not None and not value > self.gt)
                or (self.ge is not None and not value >= self.ge)
                or (self.le is not None and not value <= self.le)
            ):
                raise fail(f"is out of range ({self.bounds()})")
        if self.convert is not None:
            try:
                value = self.convert(value)
            except (InputError, ValueError) as exc:
                raise InputError(f"{where}: {self.name}={text!r}: {exc}") from None
        return value


def Int(name: str, *, ge: float | None = None, gt: float | None = None, le: float | None = None,
        default: int | None = None, help: str = "") -> Field:  # fmt: skip
    """An integer option."""
    return Field(name, "int", default, help, ge=ge, gt=gt, le=le)


def Float(name: str, *, ge: float | None = None, gt: float | None = None, le: float | None = None,
          default: float | None = None, help: str = "") -> Field:  # fmt: skip
    """A finite float option."""
    return Field(name, "float", default, help, ge=ge, gt=gt, le=le)


def Bool(name: str, *, default: bool | None = None, help: str = "") -> Field:
    """A true/false/yes/no/1/0 option."""
    return Field(name, "bool", default, help)


def Choice(
    name: str,
    choices: Sequence[str],
    *,
    default: str | None = None,
    help: str = "",
    convert: Callable[[Any], Any] | None = None,
) -> Field:
    """One word of ``choices`` (case-insensitive), optionally converted."""
    return Field(
        name, "choice", default, help, choices=tuple(c.lower() for c in choices), convert=convert
    )


def PathField(
    name: str,
    *,
    must_exist: bool = False,
    default: str | None = None,
    help: str = "",
    convert: Callable[[Any], Any] | None = None,
) -> Field:
    """A file or folder path (``must_exist``: checked), optionally converted."""
    return Field(name, "path", default, help, must_exist=must_exist, convert=convert)


def Text(name: str, *, default: str | None = None, help: str = "",
         convert: Callable[[Any], Any] | None = None) -> Field:  # fmt: skip
    """Any non-empty text, optionally converted/validated by ``convert``."""
    return Field(name, "text", default, help, convert=convert)


@dataclass(frozen=True)
class Spec:
    """A parsed spec: ``kind``, positional items (text) and typed ``options``."""

    kind: str
    positional: tuple[str, ...] = ()
    options: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class SpecKind:
    """The declaration of one spec kind.

    ARGUMENTS
        kind: the word before ``:``. fields: its options. positional: the names of its
        positional items (``("LEFT", "RIGHT")``); ``min_positional`` of them are
        required (default: all). help: one line for ``--help``. defaults_fill: also
        return the declared defaults of absent options (else absent options are left
        out, so the consumer's own defaults apply).
    """

    kind: str
    fields: tuple[Field, ...] = ()
    positional: tuple[str, ...] = ()
    help: str = ""
    min_positional: int | None = None
    defaults_fill: bool = True

    def field(self, name: str) -> Field | None:
        return next((f for f in self.fields if f.name == name), None)

    def usage(self) -> str:
        """``video:LEFT,RIGHT[,fps=FLOAT>0]`` (compact form for ``--help``)."""
        pos = ",".join(self.positional)
        opts = ",".join(f"{f.name}={f.value_form(compact=True)}" for f in self.fields)
        head = f"{self.kind}:{pos}" if pos else self.kind
        if opts:
            head += f"[{',' if pos else ':'}{opts}]"
        return head

    def help_lines(self) -> list[str]:
        """One line per option: ``name=FORM  help (default X)``."""
        out = []
        for f in self.fields:
            d = "" if f.default is None else f" (default {f.default})"
            out.append(f"{f.name}={f.value_form()}".ljust(28) + f" {f.help}{d}".rstrip())
        return out

    def parse(self, text: str, *, where: str) -> Spec:
        """Parse ``KIND[:items]`` (the kind word must be this kind)."""
        kind, _sep, rest = text.strip().partition(":")
        if kind.strip().lower() != self.kind:
            raise InputError(f"{where} {text!r}: not a {self.kind} spec")
        return self.parse_items(rest, where=f"{where} {self.kind}")

    def parse_items(self, rest: str, *, where: str) -> Spec:
        """Parse the part after ``KIND:``; ``where`` starts every error message."""
        pos: list[str] = []
        opts: dict[str, Any] = {}
        items = split_items(rest) if rest.strip() else []
        names = ", ".join(f.name for f in self.fields) or "none"
        for item, quoted in items:
            key, eq, value = item.partition("=")
            if eq and not quoted:
                key = key.strip()
                f = self.field(key)
                if f is None:
                    raise InputError(f"{where}: no option {key!r} (options: {names})")
                if key in opts:
                    raise InputError(f"{where}: option {key!r} given twice")
                opts[key] = f.parse(value, where=where)
            else:
                if not item:
                    raise InputError(f"{where}: empty item in {rest!r}")
                if opts:
                    raise InputError(
                        f"{where}: positional item {item!r} after options (put "
                        f"{','.join(self.positional) or 'items'} first)"
                    )
                pos.append(item)
        need = len(self.positional) if self.min_positional is None else self.min_positional
        if not self.positional and pos:
            raise InputError(
                f"{where}: {pos[0]!r} is not KEY=VALUE (options: {names})"
                if self.fields
                else f"{where}: takes no items, got {pos[0]!r}"
            )
        if not need <= len(pos) <= len(self.positional):
            want = "two items" if len(self.positional) == 2 else f"{len(self.positional)} item"
            if need != len(self.positional):
                want = f"{need} to {len(self.positional)} items"
            raise InputError(f"{where}: needs {want} ({self.usage()}), got {len(pos)}")
        if self.defaults_fill:
            for f in self.fields:
                if f.name not in opts and f.default is not None:
                    opts[f.name] = f.default
        return Spec(self.kind, tuple(pos), opts)


def help_text(kinds: Mapping[str, SpecKind] | Sequence[SpecKind]) -> str:
    """The ``--help`` listing of several kinds: usage line, then one line per option."""
    seq = list(kinds.values()) if isinstance(kinds, Mapping) else list(kinds)
    lines: list[str] = []
    for k in seq:
        head = k.kind + (":" + ",".join(k.positional) if k.positional else "")
        lines.append(f"  {head.ljust(22)} {k.help}")
        lines += [f"      {line}" for line in k.help_lines()]
    return "\n".join(lines)
