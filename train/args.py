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


