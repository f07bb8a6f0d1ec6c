"""Command-line options declared once, on the fields of a dataclass.

A field made with :func:`option` carries in its metadata everything its option
needs: the help text, the unit, the range or the choices, the flag (by default
``--`` and the field name with ``-`` for ``_``) and marks such as ``"resume"``
(part of a resumed run's check). From that one declaration

* :func:`add_options` adds the dataclass's options to an :class:`ArgumentParser`
  (a range becomes :func:`common.errors.int_in` / :func:`common.errors.float_in`,
  so that a bad value is one line naming the option, exit status 2 through
  :func:`common.errors.run_command`); every option's help ends with its unit,
  range and default;
* :func:`from_args` builds the dataclass from the parsed namespace;
* :func:`marked` lists the fields with a mark;
* :func:`problem` says what is wrong with a value given for a field elsewhere (a
  catalogue entry, a keyword argument): its type from the annotation, its range,
  its choices and the field's own ``check``; :func:`check_values` raises it as an
  :class:`InputError` naming the option.

Example::

    @dataclass
    class Settings:
        batch_size: int = option(16, help="items per step", unit="items", range=(1, 4096),
                                 marks=("resume",))
        evaluate: bool = option(True, flag="--no-eval", negate=True, help="score the test split")

    p = ArgumentParser(prog="tool")
    add_options(p, Settings)
    s = from_args(Settings, p.parse_args(["--batch-size", "8"]))   # Settings(batch_size=8, evaluate=True)
    marked(Settings, "resume")                                      # ("batch_size",)

Booleans: a field that defaults to False is a flag that sets it (``--overwrite``);
with ``negate=True`` the flag sets it to False (``--no-eval`` for ``evaluate``);
one that defaults to True without ``negate`` gets ``--name`` / ``--no-name``.
Fields whose ``cli`` is False (or made with :func:`dataclasses.field`) are not
options; :func:`option` with ``cli=False`` still documents, marks and checks them.
"""

from __future__ import annotations

import argparse
import dataclasses
import types
import typing
from dataclasses import MISSING
from typing import Any, Callable, Iterable

from common.errors import ArgumentParser, InputError, float_in, int_in

_KEY = "option"


@dataclasses.dataclass(frozen=True)
class Option:
    """What :func:`option` records about a field (see the module docstring)."""

    help: str
    unit: str | None = None
    range: tuple | None = None
    above: bool = False
    choices: tuple | None = None
    flag: str | None = None
    positional: bool = False
    required: bool = False
    nargs: str | int | None = None
    metavar: str | None = None
    default_text: str | None = None
    negate: bool = False
    type: Callable[[str], Any] | None = None
    cli: bool = True
    marks: frozenset = frozenset()
    check: Callable[[Any], str | None] | None = None


def option(default=MISSING, *, help: str, unit: str | None = None, range: tuple | None = None,
           above: bool = False, choices: Iterable | None = None, flag: str | None = None,
           positional: bool = False, nargs: str | int | None = None, metavar: str | None = None,
           default_text: str | None = None, negate: bool = False, type: Callable[[str], Any] | None = None,
           cli: bool = True, marks: Iterable[str] = (), check: Callable[[Any], str | None] | None = None,
           default_factory=MISSING) -> Any:
    """A dataclass field that is a command-line option.

    Args:
        default, default_factory: as for :func:`dataclasses.field`; with neither the
            option is required (or positional, with ``positional``).
        help: what the field means (the ``--help`` text and its documentation).
        unit: unit of the value (shown in ``--help``): ``"s"``, ``"items"``, ...
        range: ``(lo, hi)`` of a number, either end None for open; the parser checks it.
            ``above``: the value must be strictly greater than ``lo`` (floats).
        choices: the allowed values.
        flag: the option string (default ``--`` + the name with ``-`` for ``_``).
        positional: a positional argument instead of a flag.
        nargs, metavar: as for ``add_argument``.
        default_text: how ``--help`` shows the default (e.g. ``"the preset's"`` for None).
        negate: a boolean whose flag sets it to False.
        type: the argparse ``type`` (default: from ``range`` and the field's type).
        cli: False for a field that is no option (documented and marked only).
        marks: names :func:`marked` finds the field by, e.g. ``("resume",)``.
        check: a further test of a value that passed the type, range and choices
            (:func:`problem`): returns what is wrong with it (``"must be increasing"``) or None.
    """
    opt = Option(help=help, unit=unit, range=None if range is None else tuple(range), above=above,
                 choices=None if choices is None else tuple(choices), flag=flag, positional=positional,
                 required=default is MISSING and default_factory is MISSING and not positional,
                 nargs=nargs, metavar=metavar, default_text=default_text, negate=negate, type=type, cli=cli,
                 marks=frozenset(marks), check=check)
    return dataclasses.field(default=default, default_factory=default_factory, metadata={_KEY: opt})


def declared(cls) -> list[tuple[dataclasses.Field, Option]]:
    """``(field, Option)`` of every field of dataclass ``cls`` made with :func:`option`, in order."""
    return [(f, f.metadata[_KEY]) for f in dataclasses.fields(cls) if _KEY in f.metadata]


def marked(cls, mark: str) -> tuple[str, ...]:
    """Names of the fields of ``cls`` that carry ``mark``, in declaration order."""
    return tuple(f.name for f, o in declared(cls) if mark in o.marks)


def declared_option(cls, name: str) -> tuple[dataclasses.Field, Option]:
    """``(field, Option)`` of field ``name`` of ``cls`` (KeyError when it is no :func:`option`)."""
    for f, o in declared(cls):
        if f.name == name:
            return f, o
    raise KeyError(f"{cls.__name__} declares no option {name!r}")


def flag_of(cls, name: str) -> str:
    """The option string of field ``name`` of ``cls`` (``batch_size`` -> ``--batch-size``)."""
    return _flag(*declared_option(cls, name))


def _flag(f: dataclasses.Field, o: Option) -> str:
    return o.flag or "--" + f.name.replace("_", "-")


def _default(f: dataclasses.Field):
    if f.default is not MISSING:
        return f.default
    if f.default_factory is not MISSING:
        return f.default_factory()
    return MISSING


def _base_type(hint):
    """``int`` of ``int | None``, ``str`` of ``list[str]``; the hint itself otherwise."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        return _base_type(args[0]) if len(args) == 1 else hint
    if origin in (list, tuple):
        args = typing.get_args(hint)
        return args[0] if args else str
    return hint


def _span(o: Option) -> str:
    lo, hi = o.range
    return f"{'' if lo is None else ('> ' if o.above else '') + str(lo)}..{'' if hi is None else hi}"


def _shown(value) -> str:
    if isinstance(value, bool):
        return "on" if value else "off"
    if value is None:
        return "none"
    if isinstance(value, (list, tuple)):
        return " ".join(map(str, value)) if value else "none"
    return str(value)


def help_text(f: dataclasses.Field, o: Option) -> str:
    """The ``--help`` text of a field: its help, then ``[unit, range]`` and the default."""
    text = o.help.rstrip(".")
    extra = [x for x in (o.unit, _span(o) if o.range else None) if x]
    if extra:
        text += f" [{', '.join(extra)}]"
    default = _default(f)
    if o.required:
        text += " (required)"
    elif o.negate:
        text += f" (default: {o.default_text or _shown(default)}; {_flag(f, o)} turns it off)"
    elif not o.positional:
        text += f" (default: {o.default_text or _shown(default)})"
    return text.replace("%", "%%")


def add_options(parser: ArgumentParser | argparse._ArgumentGroup, cls, skip: Iterable[str] = ()) -> None:
    """Add an argument to ``parser`` for every option of dataclass ``cls`` (but those named in ``skip``)."""
    hints = typing.get_type_hints(cls)
    skip = set(skip)
    for f, o in declared(cls):
        if not o.cli or f.name in skip:
            continue
        kw: dict[str, Any] = {"help": help_text(f, o)}
        base = _base_type(hints[f.name])
        default = _default(f)
        if base is bool and not o.positional:
            if o.negate:
                kw.update(action="store_false", default=True if default is MISSING else default)
            elif default is True:
                kw.update(action=argparse.BooleanOptionalAction, default=True)
            else:
                kw.update(action="store_true", default=False)
        else:
            kw["type"] = o.type or _parse_type(base, o)
            for key in ("choices", "nargs", "metavar"):
                if getattr(o, key) is not None:
                    kw[key] = getattr(o, key)
            if default is not MISSING:
                kw["default"] = default
        if o.positional:
            parser.add_argument(f.name, **kw)
        else:
            parser.add_argument(_flag(f, o), dest=f.name, required=o.required, **kw)


def _parse_type(base, o: Option):
    """The argparse ``type`` of a field's base type: checked numbers, else the type itself."""
    if base is int:
        return int_in(*(o.range or (None, None)))
    if base is float:
        return float_in(*o.range, above=o.above) if o.range else float
    return None if base is str else base


def from_args(cls, args: argparse.Namespace, **values):
    """An instance of ``cls`` from the parsed ``args`` (its options' values) and ``values``
    (fields that are no options, or values to use instead)."""
    got = {f.name: getattr(args, f.name) for f, o in declared(cls) if o.cli and hasattr(args, f.name)}
    return cls(**{**got, **values})


# ----------------------------------------------------------------------------
# values given elsewhere than on the command line (a catalogue, keyword arguments)


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _in_range(v, o: Option) -> bool:
    lo, hi = o.range
    low = lo is not None and (v <= lo if o.above else v < lo)
    return not low and not (hi is not None and v > hi)


def _scalar_problem(hint, o: Option, v) -> str | None:
    """What is wrong with ``v`` as one value of type ``hint`` with ``o``'s range (None: nothing)."""
    if hint is bool:
        return None if isinstance(v, bool) else f"must be true or false, got {v!r}"
    if hint is int:
        if not _is_int(v):
            return f"must be an integer, got {v!r}"
    elif hint is float:
        if not _is_number(v) or v != v or v in (float("inf"), float("-inf")):
            return f"must be a finite number, got {v!r}"
    elif hint is str:
        if not isinstance(v, str):
            return f"must be a string, got {v!r}"
    if o.range is not None and _is_number(v) and not _in_range(v, o):
        return f"must be in {_span(o)}, got {v!r}"
    return None


def problem(cls, name: str, value) -> str | None:
    """What is wrong with ``value`` for field ``name`` of dataclass ``cls``, or None.

    Checked from the declaration: the type of the annotation (``bool``, ``int``, ``float``
    (an int is a number too), ``str``, ``X | None``, ``tuple[X, Y]`` as a list or tuple of
    that length), the range (of each number), the choices and the field's ``check``. The
    answer reads after the field's name: ``"must be in 1..64, got 0"``.
    """
    f, o = declared_option(cls, name)
    hint = _hints(cls)[f.name]
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(hint)
        if value is None and type(None) in args:
            return None
        rest = [a for a in args if a is not type(None)]
        hint = rest[0] if len(rest) == 1 else Any
        origin = typing.get_origin(hint)
    if origin is tuple and Ellipsis not in typing.get_args(hint):
        items = typing.get_args(hint)
        if not isinstance(value, (list, tuple)) or len(value) != len(items) or any(
                _scalar_problem(h, o, v) for h, v in zip(items, value)):
            kind = "numbers" if all(h in (int, float) for h in items) else "values"
            span = f" in {_span(o)}" if o.range else ""
            return f"must be a list of {len(items)} {kind}{span}, got {value!r}"
    elif hint in (bool, int, float, str):
        text = _scalar_problem(hint, o, value)
        if text:
            return text
    if o.choices is not None and value not in o.choices:
        return f"must be one of {', '.join(map(str, o.choices))}, got {value!r}"
    return o.check(value) if o.check is not None else None


def check_values(cls, **values) -> None:
    """Refuse a bad value of a field of ``cls`` (:func:`problem`): :class:`InputError` naming its
    option (``--jobs``), or the field for one that is no option."""
    for name, value in values.items():
        text = problem(cls, name, value)
        if text:
            f, o = declared_option(cls, name)
            raise InputError(_flag(f, o) if o.cli else name, text)


_HINTS: dict = {}


def _hints(cls) -> dict:
    if cls not in _HINTS:
        _HINTS[cls] = typing.get_type_hints(cls)
    return _HINTS[cls]
