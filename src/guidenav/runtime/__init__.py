"""Runtime: the repeat pipeline and loop, robots, announcements and telemetry."""

from guidenav.lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "RepeatSettings": ".pipeline",
        "RepeatPipeline": ".pipeline",
        "build_pipeline": ".pipeline",
        "settings_from_dict": ".pipeline",
        "RepeatLoop": ".loop",
        "LoopConfig": ".loop",
        "ROBOTS": ".robots",
        "create_robot": ".robots",
        "TelemetryWriter": ".telemetry",
    },
)
