"""``torchskin train``: joint physics + age training through LightningCLI.

Every option of :class:`~torchskin.training.JointAgeModule` (``--model.*``),
:class:`~torchskin.training.FaceCurvesDataModule` (``--data.*``) and Lightning's
``Trainer`` (``--trainer.*``) can be set in the YAML and overridden on the command
line; ``--print_config`` prints the resolved config. All arguments after ``train``
go to LightningCLI, whose ``--help`` lists them.
"""
from __future__ import annotations

import argparse
import warnings


def register(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "train", help="joint physics + age training (LightningCLI: --config configs/joint.yaml, --print_config)",
        description=__doc__.split("\n\n")[1], add_help=False, allow_abbrev=False)
    parse = p.parse_known_args

    def parse_known_args(args=None, namespace=None):
        # the dispatcher's own options (--threads, --quiet) are read here; the rest is LightningCLI's
        ns, rest = parse(args, namespace)
        ns.lightning_args = rest
        return ns, []

    p.parse_known_args = parse_known_args
    return p


def run(args) -> int:
    from pytorch_lightning.cli import LightningCLI

    from ..training import FaceCurvesDataModule, JointAgeModule

    with warnings.catch_warnings():
        # LightningCLI warns when sys.argv also holds arguments: here they are the dispatcher's
        warnings.filterwarnings("ignore", message="LightningCLI's args parameter")
        cli = LightningCLI(JointAgeModule, FaceCurvesDataModule, args=list(args.lightning_args), run=False,
                           save_config_kwargs={"overwrite": True},
                           trainer_defaults={"accelerator": "auto", "deterministic": True,
                                             "enable_progress_bar": bool(args.progress)})
    cli.trainer.fit(cli.model, cli.datamodule)
    for row in cli.trainer.test(cli.model, cli.datamodule, verbose=False):
        print("  ".join(f"{k} {v:.4g}" for k, v in sorted(row.items())))
    return 0
