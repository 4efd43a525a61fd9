"""Localization: the coarse Bayes filter over keyframes and the fine route-frame estimate."""

from guidenav.lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "Localizer": ".localizer",
        "LocalizerConfig": ".localizer",
        "FILTERS": ".bayes_filter",
        "FineLocalizer": ".fine_localizer",
        "RouteFrameEstimator": ".route_frame",
        "RouteFrameConfig": ".route_frame",
        "RouteMeasurer": ".route_measurement",
        "MeasurementConfig": ".route_measurement",
        "TaughtPath": ".taught_path",
    },
)
