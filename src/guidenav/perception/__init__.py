"""Perception: global descriptors, local features, heading, relative and absolute pose."""

from guidenav.lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "DESCRIPTORS": ".descriptors",
        "create_descriptor": ".descriptors",
        "EXTRACTORS": ".features",
        "MATCHERS": ".features",
        "create_extractor": ".features",
        "create_matcher": ".features",
        "RelativePoseEstimator": ".relative_pose",
        "PoseConfig": ".relative_pose",
        "HeadingEstimator": ".heading",
        "solve_pnp": ".absolute_pose",
    },
)
