"""The output options of the commands that stage their output folder beside --out (align, age-study, compare-curet),
and the one description of that policy (:func:`torchskin.io.staged_output`)."""
from __future__ import annotations

import argparse


def swapped_output_policy(run: str, what: str) -> str:
    """The help text of the output policy: ``run`` names one run (``"study"``), ``what`` its output's owner."""
    return (f"The outputs are written into a fresh folder beside --out, put in place when the {run} "
            f"finishes; an interrupted {run} (exit 130 on Ctrl-C, 143 on SIGTERM) leaves the previous output as "
            f"it was. A previous {what}'s output (a folder whose manifest, .torchskin-output.json, lists what it "
            "wrote) is replaced: only the files listed go, every other file stays. Any other folder that is not "
            "empty is refused unless --overwrite; an --out over the input is refused.")


def add_output_options(p: argparse.ArgumentParser, what: str, help: str, **out: object) -> None:
    """``--out`` (with ``help`` and argparse keywords ``out``) and ``--overwrite`` for ``what``'s output."""
    p.add_argument("--out", metavar="DIR", help=help, **out)
    p.add_argument("--overwrite", action="store_true",
                   help=f"write into --out even when it is not a previous {what}'s output, keeping every file no "
                        "manifest lists (a run that would replace one of them is refused)")
