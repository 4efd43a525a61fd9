"""User-facing errors.

Anything a user can cause (a damaged map, a missing camera, an absent model file, a wrong
image size) raises ``GuideNavError``. The CLI turns it into one line on stderr and exit
code 2, so a traveller's or trainer's mistake never shows up as a traceback.
"""


class GuideNavError(Exception):
    """A problem the user can fix; its message is one line that says what to do."""

    exit_code = 2


class MapFileError(GuideNavError):
    """The map file is damaged, too new, or built with another descriptor configuration."""


class MapConflictError(MapFileError):
    """An edit was made from a view of a route that another writer has changed since."""


class SourceError(GuideNavError):
    """A frame source cannot be opened or yields frames we cannot use."""


class FrameDefect(SourceError):
    """One frame of a stream cannot be used (undecodable, truncated); the stream goes on.

    Sources turn it into a frame whose ``defect`` says why, so that teach can skip and count
    it (or stop, with ``--strict``) and repeat can treat it as a missing frame.
    """


class ModelWeightsError(GuideNavError):
    """A learned model's local checkpoint is absent or does not fit the model."""
