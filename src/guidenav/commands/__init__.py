"""One module per ``guidenav`` subcommand; each exposes ``register(subparsers)``."""
