"""Argument-parser helpers shared by the CLI (``guidenav.commands``) and the evaluations that
register their own subcommands, so that evaluation code never imports the CLI."""

import argparse


def add_parser(
    sub, name: str, help: str, description: str | None = None
) -> argparse.ArgumentParser:
    """A subcommand parser whose --help shows every default."""
    return sub.add_parser(
        name,
        help=help,
        description=description or help,
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
