"""What a route may be called: one rule for every place a route gets a name.

A name is printed by ``map ls`` one route a line, shown on the review page, typed on the
command line and stored in the map file. So it must be one line of printable characters of a
bounded length: a newline would split ``map ls``'s line in two, a control character could move
a terminal's cursor, and an unbounded name would swell every page that shows it. Teach
(``--route``), ``MapStore.begin_route``, ``map rename``, ``MapStore.rename_route`` and the
review page's rename all call ``check_route_name``.
"""

from __future__ import annotations

from guidenav.errors import MapFileError
from guidenav.mapping.map_schema import STAGING_PREFIX

MAX_ROUTE_NAME = 120  # characters: a street-to-street description fits, a pasted paragraph does not


def route_name_problem(name: object) -> str | None:
    """Why ``name`` cannot name a route, or None where it can."""
    if not isinstance(name, str) or not name.strip():
        return "a route name must not be empty"
    if name != name.strip():
        return "a route name must not start or end with spaces"
    if len(name) > MAX_ROUTE_NAME:
        return f"a route name must be at most {MAX_ROUTE_NAME} characters, this one has {len(name)}"
    if not name.isprintable():
        bad = next(c for c in name if not c.isprintable())
        return f"a route name must be one line of printable characters, this one holds {bad!r}"
    if name.startswith(STAGING_PREFIX):
        return f"a route name must not start with {STAGING_PREFIX!r}"
    return None


def check_route_name(name: object) -> str:
    """``name`` where it may name a route; otherwise a one-line MapFileError that says why."""
    problem = route_name_problem(name)
    if problem:
        shown = name if not isinstance(name, str) or len(name) <= 40 else name[:40] + "..."
        raise MapFileError(f"{problem}; got {shown!r}")
    return name
