"""The teach stage: source -> quality gate -> descriptor -> selector -> map file.

``teach`` runs it over a source and is what every caller uses (the teach command, the
simulator's scenarios, the benches). Its steps each have a module: the frame loop
(``teach.frames``: each frame judged, described and offered to the selector, each keyframe
committed as soon as it is chosen), the finishing of the route (``teach.finish``: the
destination kept, a route repeat could not follow refused, the metric structure built, turns
and the trainer's marks placed) and ``--record`` (``teach.recorder``). This module opens the
route in the map file and closes it: only a teach that finished marks its route complete. An
interrupted teach leaves a valid, incomplete route holding every keyframe chosen so far (with
``keep_partial``), or none. Re-teaching an existing route (``overwrite``) goes through a hidden
staging route that replaces the old one only when the new teach has finished (see
mapping.writer).
"""

from __future__ import annotations

import dataclasses
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from guidenav.config import check_ranges, dataclass_from_dict, setting
from guidenav.errors import GuideNavError, MapFileError
from guidenav.mapping.map_blobs import KeyframeImageConfig
from guidenav.mapping.store import MapStore
from guidenav.mapping.structure_config import StructureConfig
from guidenav.perception.descriptors.base import GlobalDescriptor, fingerprint
from guidenav.progress import progress_bar
from guidenav.sources import FrameLimits, FrameSource
from guidenav.teach.finish import finish_teach
from guidenav.teach.frames import RouteBuilder, read_frames
from guidenav.teach.marks import MarkSource, PlacedMark
from guidenav.teach.quality import QualityConfig
from guidenav.teach.recorder import RecordConfig, Recorder
from guidenav.teach.selection import KeyframeSelector
from guidenav.teach.turns import ProposedTurn, TurnConfig


@dataclass(frozen=True)
class TeachConfig:
    quality: QualityConfig = field(default_factory=QualityConfig)
    keyframe_images: KeyframeImageConfig = field(default_factory=KeyframeImageConfig)
    record: RecordConfig = field(default_factory=RecordConfig)
    structure: StructureConfig = field(default_factory=StructureConfig)
    turns: TurnConfig = field(default_factory=TurnConfig)  # turn landmarks proposed from the motion
    frames: FrameLimits = field(default_factory=FrameLimits)  # checked in each frame's header
    batch_size: int = setting(16, ge=1, le=1024)  # frames per descriptor call
    # how late a trainer's mark key comes while the robot walks (s): the mark is placed where the
    # robot was this long before the press (teach.marks.backdated). A simple visual reaction is
    # 0.2-0.3 s; judging a moving robot's front against the edge and pressing a remote's key
    # takes longer. Erring long stops the robot short of a curb, the safe side. 0: as pressed
    mark_reaction_s: float = setting(0.5, ge=0, le=2)
    keep_last_frame: bool = True  # the route's end (the destination) is always a keyframe
    # share of the frames that must be usable (neither damaged nor of another size) for the
    # route to be saved: a teach that skipped most of its recording has not taught that route
    min_kept: float = setting(0.5, ge=0, le=1)

    def __post_init__(self) -> None:
        check_ranges(self, "teach")


def teach_config(settings: dict) -> TeachConfig:
    """Nested settings, as ``--set`` gives them to ``guidenav teach``, as the teach's config; an
    unknown key or a wrong type is a one-line error. Every caller that teaches from settings
    (the teach command, the simulator's scenarios, the benches) builds its config here."""
    return dataclass_from_dict(TeachConfig, settings, where="teach")


@dataclass(frozen=True)
class TeachResult:
    route: str
    frames: int
    keyframes: int
    kept: dict[str, int]  # keyframes by the reason they were kept
    rejected: dict[str, int]  # frames refused by the quality gate, by reason
    seconds: float
    length_m: float  # 0 without odometry
    has_odometry: bool  # some frame carried odometry (so a --record bag has an /odom topic)
    scale_source: str = "none"  # of the 3D points (mapping.structure): odometry | ground_plane | none
    keyframes_with_points: int = 0
    mean_points: float = 0.0  # 3D points per keyframe, over all keyframes
    structure_seconds: float = 0.0
    structure_reason: str = ""  # why there are no 3D points, where there are none
    skipped: dict[str, int] = field(default_factory=dict)  # unusable frames left out, by reason
    first_skipped: str = ""  # the first of them, in words
    stopped_by_user: bool = False  # a live teach ended with Ctrl-C (its usual end)
    turns: tuple[ProposedTurn, ...] = ()  # marked as turn landmarks (teach.turns)
    marks: tuple[PlacedMark, ...] = ()  # landmarks the trainer marked while teaching (teach.marks)

    @property
    def fps(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else 0.0


def teach(
    source: FrameSource,
    descriptor: GlobalDescriptor,
    selector: KeyframeSelector,
    store: MapStore,
    route: str,
    *,
    config: TeachConfig | None = None,
    source_spec: str = "",
    overwrite: bool = False,
    record: str | Path | None = None,
    progress: bool = True,
    strict: bool = False,
    keep_partial: bool = False,
    marks: Sequence[MarkSource] = (),
) -> TeachResult:
    """Teach ``route`` from ``source`` into ``store``; returns what was kept and rejected.

    ``record`` is a bag directory to create (a ``.mcap`` suffix is dropped from its name).
    Unusable frames (damaged, or not the route's size) are skipped and counted; ``strict``
    makes the first one fatal. A teach that fails leaves no route behind, unless
    ``keep_partial`` asks to keep what was taught as an incomplete route. A live source has
    no end of its own: Ctrl-C ends its teach, and the route is finished as usual. ``marks``:
    where the trainer's landmark marks come from (the terminal keys, a DDS topic).
    """
    config = config or TeachConfig()
    damage = store.checksum_damage(skip=route if overwrite else None)
    if damage:  # a new route must not go into a file that is rotting under the others
        raise MapFileError(
            f"{store.path} holds damaged data ({damage[0]}"
            + (f", and {len(damage) - 1} more" if len(damage) > 1 else "")
            + "); `guidenav map check` lists it per route: teach into another file, or drop or "
            "re-teach (--overwrite) what is damaged first"
        )
    target = store.begin_route(
        route,
        source=source_spec,
        descriptor_name=descriptor.name,
        descriptor_config=dataclasses.asdict(descriptor.config),
        fingerprint=fingerprint(descriptor),
        descriptor_dim=descriptor.dim,
        selector_name=selector.name,
        selector_config=dataclasses.asdict(selector.config),  # type: ignore[attr-defined]
        intrinsics=source.intrinsics,
        overwrite=overwrite,
    )
    staging = target != route
    try:
        recorder = Recorder(Path(record), source, config.record) if record else None
    except GuideNavError:
        store.delete_route(target)  # nothing was taught: leave no empty route behind
        raise
    run = RouteBuilder(descriptor, selector, store, target, config, recorder, strict, marks)
    start = time.perf_counter()
    bar = progress_bar(
        total=source.frame_count, unit="frame", desc=f"teach {route}", file=sys.stderr, disable=not progress
    )
    stopped = False
    try:
        try:
            stopped = read_frames(source, run, bar, config.batch_size)
        finally:
            bar.close()
            if recorder:
                recorder.writer.close()
        finished = finish_teach(run, route, source_spec, progress)
    except BaseException:
        # An overwrite that did not finish keeps the old route and no half of the new one; a
        # new route that did not finish is removed, so that teaching it again needs no
        # --overwrite and nobody repeats a route that ends where the teach failed.
        if staging or not keep_partial or run.keyframes == 0:
            store.delete_route(target)
        raise
    store.finish_route(target)
    return TeachResult(
        route=route,
        frames=run.frames,
        keyframes=run.keyframes,
        kept=dict(run.kept),
        rejected=dict(run.rejected),
        seconds=time.perf_counter() - start,
        length_m=run.distance_m,
        has_odometry=run.prev_odometry is not None,
        scale_source=finished.structure.scale_source,
        keyframes_with_points=finished.structure.keyframes_with_points,
        mean_points=finished.structure.mean_points,
        structure_seconds=float(sum(finished.structure.info.get("seconds", {}).values())),
        structure_reason=str(finished.structure.info.get("reason", "")),
        skipped=dict(run.skipped),
        first_skipped=run.first_skipped,
        stopped_by_user=stopped,
        turns=finished.turns,
        marks=finished.marks,
    )
