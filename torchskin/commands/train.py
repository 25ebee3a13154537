"""``torchskin train``: joint physics + age training through LightningCLI.

Every option of :class:`~torchskin.training.JointAgeModule` (``--model.*``),
:class:`~torchskin.training.FaceCurvesDataModule` (``--data.*``) and Lightning's
``Trainer`` (``--trainer.*``) can be set in the YAML and overridden on the command
line; ``--print_config`` prints the resolved config. Without ``--config`` the packaged joint.yaml
is used (``torchskin config joint`` prints it). Relative paths in a config file are taken against its
folder, those of the packaged config and of the command line against the working folder.
``--ckpt_path CKPT`` resumes from a checkpoint (e.g. the last one written before a Ctrl-C).
All arguments after ``train`` go to LightningCLI, whose ``--help`` lists them.

Every value is checked before anything is seeded, rendered or written: a bad one stops it with one
line naming the option (exit status 2).

It prints the test metrics and the checkpoint written (for ``torchskin predict``), once, from rank 0
under DDP (``--trainer.strategy ddp`` or ``ddp_spawn``). Ctrl-C or
SIGTERM stops it with one line and exit status 130 or 143; the checkpoints of finished epochs stay.
"""
from __future__ import annotations

import argparse
import logging
import warnings
from pathlib import Path

PACKAGED = "joint"   # the packaged config used without --config


def register(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "train", help="joint physics + age training (LightningCLI; default config: the packaged joint.yaml; "
                      "--print_config)",
        description=__doc__.split("\n\n")[1], add_help=False, allow_abbrev=False)
    parse = p.parse_known_args

    def parse_known_args(args=None, namespace=None):
        # the dispatcher's own options (--threads, --quiet) are read here; the rest is LightningCLI's
        ns, rest = parse(args, namespace)
        ns.lightning_args = rest
        return ns, []

    p.parse_known_args = parse_known_args
    return p


def _resolved_configs(args: list[str]) -> list[str]:
    """``args`` with each ``--config FILE`` read here (one-line errors naming the file) and passed
    on as YAML text whose relative paths are resolved against FILE's folder; without any, the packaged
    joint.yaml goes first, its relative paths resolved against the working folder."""
    import yaml

    from ..config import config_base_dir, load_config, load_packaged_config
    from ..training.run import resolve_config_paths

    def text(config: dict, path: Path | None) -> str:
        return yaml.safe_dump(resolve_config_paths(config, config_base_dir(path)), sort_keys=False)

    out, i = [], 0
    while i < len(args):
        arg = args[i]
        name, eq, value = arg.partition("=")
        if name in ("-c", "--config") and (eq or i + 1 < len(args)):
            if not eq:
                i, value = i + 1, args[i + 1]
            path = Path(value)
            out += ["--config", text(load_config(path), path)]
        else:
            out.append(arg)
        i += 1
    if "--config" not in out:
        out = ["--config", text(load_packaged_config(PACKAGED), None), *out]
    return out


def run(args) -> int:
    from jsonargparse import ArgumentError
    from lightning_fabric.utilities.exceptions import MisconfigurationException

    from ..errors import InputError
    from ..training import FaceCurvesDataModule, JointAgeModule
    from ..training.lightning_cli import TrainCLI
    from ..training.run import checkpoint_file, interrupts_raised

    lightning_args = _resolved_configs(list(args.lightning_args))
    # Lightning's INFO notices (accelerators found, "Seed set", "💡 Tip: …") are not this command's
    # output; its warnings still come through the warnings module (two are filtered below)
    notices = [logging.getLogger(n) for n in ("pytorch_lightning", "lightning_fabric", "lightning_utilities")]
    levels = [log.level for log in notices]
    for log in notices:
        log.setLevel(logging.WARNING)
    try:
        with warnings.catch_warnings():
            # LightningCLI warns when sys.argv also holds arguments: here they are the dispatcher's
            warnings.filterwarnings("ignore", message="LightningCLI's args parameter")
            # Lightning's own notices, about its packaging and internals, not about this run
            warnings.filterwarnings("ignore", message=".*`tensorboardX` has been removed as a dependency")
            warnings.filterwarnings("ignore", message=r".*isinstance\(treespec, LeafSpec\)` is deprecated")
            # resuming writes into a new version folder, as intended: the checkpoint callback's notice
            warnings.filterwarnings("ignore", message="The dirpath has changed from")
            # seed_everything left at true draws a seed, and Lightning says so in a warning
            warnings.filterwarnings("ignore", message="No seed found")
            try:
                cli = TrainCLI(JointAgeModule, FaceCurvesDataModule, args=lightning_args, run=False,
                               parser_kwargs={"prog": "torchskin train", "exit_on_error": False},
                               save_config_kwargs={"overwrite": True},
                               trainer_defaults={"accelerator": "auto", "deterministic": True,
                                                 "enable_model_summary": False,
                                                 "enable_progress_bar": bool(args.progress)})
            except ArgumentError as exc:
                raise InputError(str(exc)) from None
            except MisconfigurationException as exc:      # the Trainer refusing a value, before any work
                raise InputError(f"trainer: {exc}") from None
            ckpt_path = checkpoint_file(cli.config.get("ckpt_path"))
            with interrupts_raised(cli.trainer):
                cli.trainer.fit(cli.model, cli.datamodule, ckpt_path=ckpt_path, weights_only=True)
                rows = cli.trainer.test(cli.model, cli.datamodule, verbose=False)
        if cli.trainer.is_global_zero:      # under DDP every rank runs this command: one report
            for row in rows:
                print("  ".join(f"{k} {v:.4g}" for k, v in sorted(row.items())))
            callback = cli.trainer.checkpoint_callback
            if callback is not None and callback.best_model_path:
                print(f"checkpoint {callback.best_model_path}")
    finally:
        for log, level in zip(notices, levels):
            log.setLevel(level)
    return 0
