"""The ``torchskin`` subcommands, one module each: ``register(subparsers) -> parser`` and ``run(args) -> int``."""
