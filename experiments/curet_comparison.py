"""The thesis's chapter 3 comparison on real CUReT data: ``torchskin compare-curet`` with this
repository's defaults.

    python experiments/curet_comparison.py [--config curet.yaml] [--data DIR] [--out DIR]
                                           [--threads N] [--quiet]

Fits every model to every sample and channel and writes, atomically, a CSV of all
fits, a Markdown report with Tables 3.2–3.4 beside the thesis's values, and the
figures (predictions for Figs 3.12/3.13, fitted spheres for Fig 3.14). The data are
found as by the command (--data, the config's ``data``, ``$TORCHSKIN_DATA/curet``),
with ``$TORCHSKIN_DATA`` defaulting to ``../shared/data`` beside the repository. Without --config
the packaged curet.yaml is used, and the output goes to out/curet_comparison of this repository
unless --out says otherwise.
"""
from __future__ import annotations

import argparse
import os
import sys
from importlib import resources
from pathlib import Path

from torchskin import cli
from torchskin.config import DATA_VARIABLE

ROOT = Path(__file__).resolve().parents[1]


def build_parser():
    """The command's parser with ``--config`` optional, defaulting to the packaged curet.yaml."""
    parser = cli.build_parser()
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    command = commands.choices["compare-curet"]
    command.prog = "python experiments/curet_comparison.py"
    config = command._option_string_actions["--config"]
    config.required, config.default = False, str(resources.files("torchskin") / "configs" / "curet.yaml")
    config.help = "YAML config (default: the packaged curet.yaml, with --out under this repository)"
    return parser


def _given(argv: list[str], option: str) -> bool:
    return any(a == option or a.startswith(option + "=") for a in argv)


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    os.environ.setdefault(DATA_VARIABLE, str(ROOT.parent / "shared" / "data"))
    if not _given(argv, "--config") and not _given(argv, "--out"):
        argv += ["--out", str(ROOT / "out" / "curet_comparison")]   # not the packaged config's folder
    return cli.main(["compare-curet", *argv], parser=build_parser())


if __name__ == "__main__":
    from results_docs import run_with_docs  # --write-docs: this run's tables onto docs/results.md

    raise SystemExit(run_with_docs(main, "curet_comparison"))
