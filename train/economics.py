"""``subsearch economics``: the equipment cost-benefit table (paper eq 7-13, Table 2)."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from train.args import Subcommand, dedent

__all__ = ["ECONOMICS"]


def _add_economics_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--catalog",
        type=Path,
        metavar="FILE",
        help="equipment catalog TOML ([equipment.<key>] tables); default: the "
        "packaged catalog, the paper's Table 2",
    )


def _run_economics(args: argparse.Namespace) -> int:
    from subsearch_env.economics import economics_table
    from subsearch_env.sensors import load_catalog

    if args.catalog is not None and not args.catalog.is_file():
        raise ValueError(f"--catalog {os.fspath(args.catalog)!r}: no such file")
    print(economics_table(load_catalog(args.catalog)))
    return 0


ECONOMICS = Subcommand(
    name="economics",
    help="equipment cost-benefit table (entropy weight method, paper eq 7-13, Table 2)",
    description=dedent(
        """
        Rank the search and rescue equipment by cost-effectiveness ratio, CER = E / C, with
        the entropy weight method of the paper's §3.2 (eq 7-13), within each function group
        (detection, rescue). The paper's printed CER column is shown beside the computed one:
        it does not follow from the paper's own formulas and is used nowhere.
        """
    ),
    epilog=dedent(
        """
        catalog format (TOML), one table per item:
          [equipment.sk150]
          name = "Tritech SEK SK150 Side Scan Sonar"
          function = "detection"   # or "rescue"
          ...                      # costs C1, C2, range D, stability S, feasibility F
        (see subsearch_env/data/equipment.toml for every field)

        examples:
          subsearch economics
          subsearch economics --catalog my_fleet.toml
        """
    ),
    add_arguments=_add_economics_arguments,
    run=_run_economics,
)
