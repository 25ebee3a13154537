"""``TrainCLI``: the LightningCLI of ``torchskin train``, with ``--ckpt_path`` and every value
checked as soon as it is parsed (before seeding, building the classes or rendering a cohort).

A class at module level, so that a ``ddp_spawn`` process can unpickle the trainer that refers to it.
"""
from __future__ import annotations

from typing import Optional

from pytorch_lightning.cli import LightningCLI

from .checks import check_training


class TrainCLI(LightningCLI):
    """LightningCLI with ``--ckpt_path`` (resume from a checkpoint), checking the parsed config
    with :func:`~torchskin.training.checks.check_training`."""

    def add_arguments_to_parser(self, parser) -> None:
        parser.add_argument("--ckpt_path", type=Optional[str], default=None,
                            help="resume training from this checkpoint file")

    def parse_arguments(self, parser, args) -> None:
        super().parse_arguments(parser, args)
        check_training(self.config.as_dict())
