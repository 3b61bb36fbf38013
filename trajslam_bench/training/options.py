"""``trajslam-bench train``'s options, generated from :class:`~trajslam_bench.training.config.TrainConfig`.

Each field of ``TrainConfig`` is declared with :func:`setting`, which keeps its
documentation and how it is spelled on the command line in the field's metadata. From
them:

* :func:`add_arguments` adds one option per field to an ``argparse`` parser (its help is
  the field's documentation with the field's default);
* :func:`from_namespace` builds the ``TrainConfig`` of the parsed arguments;
* :func:`to_arguments` writes a ``TrainConfig`` back as command-line arguments;
* :func:`attributes_doc` writes the fields' documentation as a docstring section.

So a default, a help text and a flag are each written once, at the field.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import textwrap
from collections.abc import Callable
from typing import Any, Literal

__all__ = ["setting", "add_arguments", "from_namespace", "to_arguments", "attributes_doc", "positive", "floats",
           "ints"]

Kind = Literal["positional", "value", "list", "pairs", "off-switch", "switch"]
"""How a field is given: a positional argument; ``--flag VALUE``; ``--flag A,B,C`` (a tuple);
``--flag KEY=VALUE`` repeated (a dict); a flag without a value that turns a ``True`` field off
(``off-switch``) or a ``False`` one on (``switch``)."""

_META = "trajslam_bench.train_option"


def positive(text: str) -> int:
    """An argparse type: a whole number >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def floats(text: str) -> list[float]:
    """An argparse type: comma-separated numbers."""
    try:
        return [float(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def ints(text: str) -> list[int]:
    """An argparse type: comma-separated whole numbers."""
    try:
        return [int(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated whole numbers, got {text!r}") from None


def setting(default: Any = dataclasses.MISSING, *, doc: str, flag: str | None = None,
            type: Callable[[str], Any] | None = None, kind: Kind = "value", metavar: str | None = None,
            always: bool = False, choices: tuple[str, ...] | None = None,
            default_factory: Any = dataclasses.MISSING) -> Any:
    """A ``TrainConfig`` field with its documentation and command-line spelling.

    Args:
        default, default_factory: as :func:`dataclasses.field` (neither: a required option).
        doc: what the setting is (the ``--help`` text and the docstring's entry).
        flag: the option (default ``--`` and the field's name with dashes).
        type: the argparse type of a value (of each element, for ``list``).
        kind: how it is given (:data:`Kind`).
        metavar: the value's name in ``--help``.
        always: written by :func:`to_arguments` even at its default.
        choices: the values allowed (argparse refuses others).
    """
    meta = {_META: {"doc": doc, "flag": flag, "type": type, "kind": kind, "metavar": metavar, "always": always,
                    "choices": choices}}
    if default_factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _options(cls: type) -> list[tuple[dataclasses.Field, dict[str, Any]]]:
    out = []
    for f in dataclasses.fields(cls):
        meta = dict(f.metadata[_META])
        meta["flag"] = meta["flag"] or "--" + f.name.replace("_", "-")
        out.append((f, meta))
    return out


def _default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return dataclasses.MISSING


def _shown(value: Any, exact: bool = False) -> str:
    # --help shows numbers short; a command line writes them exactly
    if isinstance(value, (tuple, list)):
        return ",".join(_shown(v, exact) for v in value)
    return f"{value:g}" if isinstance(value, float) and not exact else str(value)


def add_arguments(parser: argparse.ArgumentParser, cls: type) -> None:
    """One argument per field of the dataclass ``cls`` (declared with :func:`setting`); dest: the field's name."""
    for f, meta in _options(cls):
        default, doc = _default(f), meta["doc"]
        if default not in (dataclasses.MISSING, None, {}) and meta["kind"] in ("value", "list"):
            # "(Table 5.3)" becomes "(Table 5.3; default 256)"
            doc = f"{doc[:-1]}; default {_shown(default)})" if doc.endswith(")") else \
                f"{doc} (default {_shown(default)})"
        if meta["kind"] == "positional":
            parser.add_argument(f.name, help=doc, type=meta["type"] or str, choices=meta["choices"])
        elif meta["kind"] in ("off-switch", "switch"):
            parser.add_argument(meta["flag"], dest=f.name, action="store_true", help=doc)
        elif meta["kind"] == "pairs":
            parser.add_argument(meta["flag"], dest=f.name, action="append", default=[], help=doc,
                                metavar=meta["metavar"] or "KEY=VALUE")
        else:
            required = default is dataclasses.MISSING
            # the value is named after the option, not the field (--lr LR, not LEARNING_RATE)
            metavar = meta["metavar"] or meta["flag"].lstrip("-").replace("-", "_").upper()
            parser.add_argument(meta["flag"], dest=f.name, type=meta["type"] or str, help=doc, required=required,
                                default=None if required else default, metavar=metavar,
                                choices=meta["choices"])


def _pairs(items: list[str], flag: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"{flag} takes KEY=VALUE, got {item!r}")
        try:
            out[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            out[key.strip()] = value
    return out


def from_namespace(args: argparse.Namespace, cls: type) -> Any:
    """The ``cls`` instance of arguments parsed by a parser :func:`add_arguments` built."""
    values: dict[str, Any] = {}
    for f, meta in _options(cls):
        value = getattr(args, f.name)
        if meta["kind"] == "pairs":
            value = _pairs(value, meta["flag"])
        elif meta["kind"] == "off-switch":
            value = not value
        elif meta["kind"] == "switch":
            value = bool(value)
        elif meta["kind"] == "list" and value is not None:
            value = tuple(value)
        values[f.name] = value
    return cls(**values)


def to_arguments(config: Any) -> list[str]:
    """The command-line arguments that :func:`from_namespace` turns back into ``config``.

    Positional and required fields and those marked ``always`` are written, the others where
    they differ from what they are in a configuration given only the required fields (so a
    default that ``__post_init__`` fills in, such as a level's reward, is left out too).
    """
    options = _options(type(config))
    baseline = type(config)(**{f.name: getattr(config, f.name) for f, _ in options
                               if _default(f) is dataclasses.MISSING})
    positional: list[str] = []
    args: list[str] = []
    for f, meta in options:
        value = getattr(config, f.name)
        if meta["kind"] == "positional":
            positional.append(str(value))
        elif not meta["always"] and _default(f) is not dataclasses.MISSING and value == getattr(baseline, f.name):
            continue
        elif meta["kind"] in ("off-switch", "switch"):
            args.append(meta["flag"])
        elif meta["kind"] == "pairs":
            for k, v in value.items():
                args += [meta["flag"], f"{k}={v if isinstance(v, str) else json.dumps(v)}"]
        elif meta["kind"] == "list":
            args += [meta["flag"], _shown(value, exact=True)]
        else:
            args += [meta["flag"], str(value)]
    return positional + args


def attributes_doc(cls: type) -> str:
    """An ``Attributes:`` docstring section of the fields' documentation."""
    lines = ["", "", "    Attributes:"]
    for f, meta in _options(cls):
        lines += textwrap.wrap(f"{f.name}: {meta['doc']}.", width=100, initial_indent=" " * 8,
                               subsequent_indent=" " * 12, break_on_hyphens=False)
    return "\n".join(lines) + "\n"
