"""Mapping: keyframe selection, the teach run, the metric structure and the map file.

``teach`` is not exported here: it is also the name of the module ``guidenav.mapping.teach``,
and a package attribute cannot be both (``guidenav.teach`` is the function).
"""

from guidenav.lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "MapStore": ".map_store",
        "KeyframeImageConfig": ".map_store",
        "TeachConfig": ".teach",
        "TopoMap": ".topomap",
        "SELECTORS": ".selection",
        "DEFAULT_SELECTOR": ".selection",
    },
)
