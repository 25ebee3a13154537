"""The command line every experiment script starts from: its first docstring line and ``--threads``.

Each script adds its own options as ``name=(default, help)``; the type is the default's and the help
ends with the default, so two scripts cannot describe one option differently by accident.
"""
from __future__ import annotations

import argparse


def experiment_parser(doc: str, threads: bool = True, **options: tuple[object, str]) -> argparse.ArgumentParser:
    """A parser with ``--threads`` (default 1; none if ``threads`` is False) and ``--NAME`` for each
    ``NAME=(default, help)`` (a default of None: a string option whose help says its default)."""
    parser = argparse.ArgumentParser(description=doc.strip().split("\n")[0])
    if threads:
        parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    for name, (default, text) in options.items():
        kind = str if default is None else type(default)
        parser.add_argument("--" + name.replace("_", "-"), type=kind, default=default,
                            help=text if default is None else f"{text} (default {default})")
    return parser
