"""What the ``subsearch`` subcommands share: the :class:`Subcommand` record, argument types
and output-path checks. It imports no command module (each command's module imports it), so
there is no import loop between :mod:`train.cli` and the commands.

Argument types raise ``argparse.ArgumentTypeError``, which argparse turns into a usage error.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import sys
import textwrap
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "Subcommand",
    "check_output_path",
    "check_plot_format",
    "dedent",
    "integer",
    "parse_override",
    "positive_float",
    "positive_int",
    "unit_interval",
]


@dataclass(frozen=True)
class Subcommand:
    """One ``subsearch`` subcommand (see the module docstring)."""

    name: str
    help: str
    """One line, shown in ``subsearch --help``."""
    description: str
    """Paragraph(s) at the top of ``subsearch NAME --help``."""
    epilog: str
    """Examples and notes at the bottom of ``subsearch NAME --help`` (kept as written)."""
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]



def dedent(text: str) -> str:
    """Text of a docstring-style literal without its indentation and outer blank lines."""
    return textwrap.dedent(text).strip("\n")


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer (at least 1), got {value}")
    return value


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_BARE_WORD = re.compile(r"[A-Za-z_][A-Za-z0-9_.\-]*\Z")


def parse_override(text: str) -> tuple[str, Any]:
    """Parse one ``--set KEY=VALUE``; VALUE is a TOML value (``0.5``, ``[16, 16]``, ``true``,
    ``"ionian"``). A bare word that is not TOML (``ionian``) is taken as a string.

    Raises:
        argparse.ArgumentTypeError: naming what is malformed.
    """
    key, sep, raw = text.partition("=")
    key, raw = key.strip(), raw.strip()
    if not sep:
        raise argparse.ArgumentTypeError(f"malformed override {text!r}: expected KEY=VALUE")
    if not _KEY.match(key):
        raise argparse.ArgumentTypeError(
            f"malformed override {text!r}: {key!r} is not a scenario field name"
        )
    if not raw:
        raise argparse.ArgumentTypeError(f"malformed override {text!r}: the value is empty")
    try:
        value = tomllib.loads(f"value = {raw}")["value"]
    except tomllib.TOMLDecodeError as exc:
        if _BARE_WORD.match(raw) and raw not in ("true", "false", "inf", "nan"):
            return key, raw
        raise argparse.ArgumentTypeError(
            f"malformed override {text!r}: {raw!r} is not a TOML value ({exc})"
        ) from None
    return key, value


def unit_interval(text: str) -> float:
    """A number in (0, 1]."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number in (0, 1], got {text!r}") from None
    if not 0.0 < v <= 1.0:
        raise argparse.ArgumentTypeError(f"must be in (0, 1], got {text!r}")
    return v


def check_output_path(path: Path | None, option: str) -> None:
    if path is None:
        return
    if path.is_dir():
        raise ValueError(f"{option} {os.fspath(path)!r} is a directory; give a file name")
    parent = path.parent
    if not parent.is_dir():
        raise ValueError(
            f"{option} {os.fspath(path)!r}: directory {os.fspath(parent)!r} does not exist"
        )


def check_plot_format(path: Path | None) -> None:
    if path is None:
        return
    from matplotlib.figure import Figure

    supported = Figure().canvas.get_supported_filetypes()
    fmt = path.suffix[1:].lower() or "png"
    if fmt not in supported:
        raise ValueError(
            f"--plot {os.fspath(path)!r}: unsupported image format {fmt!r}; "
            f"use one of {sorted(supported)}"
        )


def report_paths(json_path: Path | None, markdown: Path | None, plot: Path | None,
                 markdown_option: str, plot_option: str) -> tuple[Path | None, Path | None]:
    """The Markdown and figure paths of a command that writes ``--json FILE``: the ones given,
    or FILE.md and FILE.png beside the JSON; every path checked (its folder exists, it is not
    a folder, the figure's format is one matplotlib writes)."""
    if json_path is not None:
        markdown = markdown or json_path.with_suffix(".md")
        plot = plot or json_path.with_suffix(".png")
    for path, option in ((json_path, "--json"), (markdown, markdown_option), (plot, plot_option)):
        check_output_path(path, option)
    check_plot_format(plot)
    return markdown, plot


# ---------------------------------------------------------------------------------------
# dataclass fields as options (CleanRL's ``Args`` with tyro, done with argparse)
# ---------------------------------------------------------------------------------------
def field_docs(cls: type) -> dict[str, str]:
    """The docstring written under each field of dataclass ``cls`` (read from its source)."""
    import ast
    import inspect

    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body
    docs: dict[str, str] = {}
    for node, nxt in zip(body, body[1:], strict=False):
        if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
                and isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant)
                and isinstance(nxt.value.value, str)):
            docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


def add_dataclass_arguments(
    p: argparse.ArgumentParser,
    cls: type,
    types: dict[str, Callable[[str], Any]] | None = None,
    skip: tuple[str, ...] = (),
) -> None:
    """One ``--field-name`` option per field of dataclass ``cls``, its help the field's
    docstring; booleans get ``--x/--no-x``; ``list`` fields are repeatable. ``types``: the
    argument type of a field (default: from the default value: int, float, str)."""
    import dataclasses

    docs = field_docs(cls)
    types = types or {}
    for f in dataclasses.fields(cls):
        if f.name in skip:
            continue
        flag = "--" + f.name.replace("_", "-")
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        help_text = docs.get(f.name, "").replace("%", "%%")
        if isinstance(default, bool):
            p.add_argument(flag, dest=f.name, action=argparse.BooleanOptionalAction,
                           default=default, help=help_text)
        elif isinstance(default, list):
            p.add_argument(flag, dest=f.name, action="append", default=[],
                           type=types.get(f.name, str), metavar=f.name.upper(),
                           help=help_text + " (repeatable)")
        else:
            kind = types.get(f.name) or (type(default) if default is not None else str)
            p.add_argument(flag, dest=f.name, type=kind, default=default,
                           metavar=f.name.upper(), help=help_text + " (default: %(default)s)")


def dataclass_from_namespace(cls: type, args: argparse.Namespace):
    """An instance of dataclass ``cls`` from the options :func:`add_dataclass_arguments`
    declared (fields absent from ``args`` keep their defaults)."""
    import dataclasses

    names = {f.name for f in dataclasses.fields(cls)}
    return cls(**{k: v for k, v in vars(args).items() if k in names})
