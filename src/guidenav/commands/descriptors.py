"""``guidenav descriptors``: every registered global descriptor with its default settings."""

from __future__ import annotations

from guidenav.arguments import add_parser
from guidenav.config import describe_defaults
from guidenav.perception.descriptors import DEFAULT_DESCRIPTOR, DESCRIPTORS, load_backends


def register(sub) -> None:
    parser = add_parser(sub, "descriptors", "list the global descriptors and their default settings")
    parser.set_defaults(func=run)


def run(args) -> int:
    load_backends()
    for name in DESCRIPTORS.names():
        entry = DESCRIPTORS.entry(name)
        default = "  (default)" if name == DEFAULT_DESCRIPTOR else ""
        print(f"{name}{default}: {entry.summary}")
        print(f"    {describe_defaults(entry.config_cls) or '(no settings)'}")
    return 0
