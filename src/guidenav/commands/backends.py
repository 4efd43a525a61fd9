"""``guidenav backends``: every pluggable part, registered or present but unavailable here, with defaults.

One listing for every registry (see ``guidenav.registry``), so a user finds which backends
exist, which one is the default, and every setting ``--set`` can change, without reading code.
"""

from __future__ import annotations

from guidenav.arguments import add_parser
from guidenav.config import describe_defaults
from guidenav.localization.bayes_filter import FILTERS
from guidenav.localization.localizer import DEFAULT_FILTER
from guidenav.mapping.selection import DEFAULT_SELECTOR, SELECTORS
from guidenav.perception.descriptors import DEFAULT_DESCRIPTOR, DESCRIPTORS
from guidenav.perception.features import DEFAULT_EXTRACTOR, DEFAULT_MATCHER, EXTRACTORS, MATCHERS
from guidenav.registry import Registry
from guidenav.runtime.announcer import ANNOUNCERS
from guidenav.runtime.robots import ROBOTS

# family -> (heading, registry, its default, where a user chooses it)
FAMILIES: dict[str, tuple[str, Registry, str, str]] = {
    "descriptor": ("global descriptors", DESCRIPTORS, DEFAULT_DESCRIPTOR, "teach --descriptor"),
    "extractor": ("local feature extractors", EXTRACTORS, DEFAULT_EXTRACTOR, "--set pose.extractor"),
    "matcher": ("local feature matchers", MATCHERS, DEFAULT_MATCHER, "--set pose.matcher"),
    "selector": ("keyframe selectors", SELECTORS, DEFAULT_SELECTOR, "teach --selector"),
    "filter": ("filter modes", FILTERS, DEFAULT_FILTER, "--set localizer.filter"),
    "robot": ("robots", ROBOTS, "null", "repeat --robot"),
    "announcer": ("announcers", ANNOUNCERS, "auto", "repeat --announcer"),
}


def register(sub) -> None:
    parser = add_parser(
        sub, "backends", "list every backend (descriptors, features, robots...) with its defaults"
    )
    parser.add_argument(
        "family",
        nargs="?",
        choices=list(FAMILIES),
        help="list only this family (all of them when left out)",
    )
    parser.set_defaults(func=run)


def run(args) -> int:
    for family, (heading, registry, default, chosen_by) in FAMILIES.items():
        if args.family not in (None, family):
            continue
        print(f"{heading} ({chosen_by}):")
        for name in registry.names():
            mark = "  (default)" if name == default else ""
            if name in registry.unavailable:
                print(f"  {name}: unavailable here: {registry.unavailable[name]}")
                continue
            entry = registry.entry(name)
            print(f"  {name}{mark}: {entry.summary}")
            print(f"      {describe_defaults(entry.config_cls) or '(no settings)'}")
    return 0
