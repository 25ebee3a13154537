"""``torchskin config``: print a packaged default config, or write it out to start from.

The default configs ship inside the package: 'torchskin train' uses joint.yaml and
'torchskin age-study' age_study.yaml when no --config is given; curet.yaml and sweep.yaml
are starting points for 'torchskin compare-curet' and 'torchskin sweep'. Relative paths in a
packaged config are taken against the working folder; in a written copy, like in every config file,
against the copy's folder.
"""
from __future__ import annotations

import argparse
import os


def register(subparsers) -> argparse.ArgumentParser:
    from ..config import packaged_configs

    names = ", ".join(packaged_configs())
    p = subparsers.add_parser("config", help=f"print or write out a packaged default config ({names})",
                              description=__doc__.split("\n\n", 1)[1].strip())
    p.add_argument("name", metavar="NAME", help=f"the packaged config: one of {names}")
    p.add_argument("--out", metavar="FILE", default=None,
                   help="write it to FILE (atomically) instead of printing it; default: print it")
    p.add_argument("--overwrite", action="store_true", help="replace FILE when it exists (else refused)")
    return p


def run(args) -> int:
    from ..config import packaged_config_text
    from ..errors import InputError
    from ..io import write_text

    text = packaged_config_text(args.name)
    if args.out is None:
        print(text, end="")
        return 0
    if os.path.isdir(args.out):
        raise InputError(f"--out: {args.out} is a folder; expected a file path")
    if os.path.lexists(args.out) and not args.overwrite:
        raise InputError(f"--out: {args.out} exists; pass --overwrite to replace it")
    print(f"wrote {write_text(args.out, text)}")
    return 0
