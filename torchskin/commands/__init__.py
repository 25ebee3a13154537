"""The ``torchskin`` subcommands, one module each: ``register(subparsers) -> parser`` and ``run(args) -> int``."""

__all__ = []  # reached through the torchskin command, not imported
