"""A short simulated route, taught from its MCAP bag and repeated closed-loop through RepeatPipeline."""

from pathlib import Path

import pytest
from mcap_ros2.reader import read_ros2_messages

from guidenav.eval.closed_loop.metrics import summarise
from guidenav.eval.closed_loop.scenario import ScenarioConfig, repeat_route, teach_route
from guidenav.mapping.store import MapStore
from guidenav.repeat.build import RepeatSettings
from guidenav.sim.conditions import parse_conditions
from guidenav.sim.world import TownConfig


@pytest.mark.slow
def test_short_route_repeats_without_interventions(tmp_path: Path):
    cfg = ScenarioConfig(
        town=TownConfig(blocks=4, block_m=12.0),
        route_length_m=60.0,
        min_turns=2,
        repeat_conditions=parse_conditions("overcast,moved"),
    )
    taught, _ = teach_route(cfg, tmp_path, "short", seed=3, progress=False)
    assert (tmp_path / "short_teach" / "metadata.yaml").is_file()  # a real ROS 2 bag was recorded
    assert taught.teach_result.keyframes >= 10
    _bag_reads_as_a_recording(next((tmp_path / "short_teach").glob("*.mcap")))
    log, _, _ = repeat_route(cfg, taught, RepeatSettings(), seed=3, progress=False)
    result = summarise(log, config=cfg.closed_loop)
    # The route-frame stack ran: PnP fixes against the taught points, not the two-view fallback.
    fixes = list(log.ticks["fix"])
    assert fixes.count("pnp") > 0.5 * len(fixes), {k: fixes.count(k) for k in set(fixes)}
    assert result.turns == 2
    # teach proposed the same turns from its own motion, as turn landmarks
    assert len(taught.teach_result.turns) == result.turns, taught.teach_result.turns
    with MapStore(taught.map_path) as store:
        keyframes = store.load_route(taught.route_name).keyframes
    landmarks = [(k.index, mark["type"]) for k in keyframes for mark in k.annotations.get("landmarks", [])]
    marked = [index for index, kind in landmarks if kind == "turn"]
    assert marked == [t.index for t in taught.teach_result.turns]
    # and repeat announced each of them from its landmark, a few metres before the corner
    said = zip(log.ticks["s"], log.ticks["events"], strict=True)
    cues = [(s, event) for s, events in said for event in events.split("; ") if event]
    for corner, turn in zip(log.corner_s, taught.teach_result.turns, strict=True):
        cue = f"cue:turn:{turn.direction}:"
        assert [e for s, e in cues if corner - 10.0 <= s < corner and e.startswith(cue)], (corner, turn, cues)
    assert result.turn_cues == 2 and all(3.0 <= m <= 12.0 for m in result.turn_cue_m), result.turn_cue_m
    # the trainer marked both curbs the route steps off at; the robot stopped at each, its front
    # at the edge, and crossed only on the traveller's go, braking within the harness limits
    assert [kind for _, kind in landmarks].count("curb") == len(log.curb_s) == 2
    walking = result.walking
    assert walking["curbs"]["stops"] == 2 and walking["curbs"]["entered_without_go"] == 0, walking
    assert all(abs(e) <= 0.3 for e in walking["curbs"]["stop_error_m"]), walking
    assert len(log.gos) == 2
    assert walking["smoothness"]["peak_decel"] <= 0.5 + 1e-9 and walking["smoothness"]["peak_jerk"] <= 1.0
    assert result.interventions == 0, log.interventions
    assert result.collisions == 0
    assert result.turns_ok == 2
    assert log.completed


def _bag_reads_as_a_recording(mcap: Path) -> None:
    """What Foxglove shows of the simulator's bag: 2020s stamps, moving twists, honest covariance, TF."""
    stamps, speeds, along_var, frames = [], [], [], set()
    for item in read_ros2_messages(str(mcap)):
        msg = item.ros_msg
        if hasattr(msg, "header"):
            stamps.append(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)
        if item.channel.topic.endswith("odom"):
            speeds.append(msg.twist.twist.linear.x)
            along_var.append(msg.pose.covariance[0])
            assert msg.twist.covariance[0] > 0
        if item.channel.topic in ("/tf", "/tf_static"):
            frames |= {(tf.header.frame_id, tf.child_frame_id) for tf in msg.transforms}
            stamps += [tf.header.stamp.sec for tf in msg.transforms]
    assert min(stamps) > 1_577_836_800  # after 2020-01-01: the wall clock, not 1970
    assert max(speeds) > 0.5
    assert along_var[-1] > along_var[len(along_var) // 2] > 0  # grows as it drives
    assert frames == {("base_link", "camera"), ("camera", "camera_optical"), ("odom", "base_link")}


@pytest.mark.slow
def test_the_scenario_teaches_its_maps_with_its_teach_settings(tmp_path: Path):
    """``sim eval --teach-set``: the map's 3D points come from the structure extractor set there,
    so a repeat setting that must match the map (the pose stage's features) can be measured."""
    from guidenav.teach.run import teach_config

    cfg = ScenarioConfig(
        town=TownConfig(blocks=4, block_m=12.0),
        route_length_m=30.0,
        min_turns=0,
        teach=teach_config({"structure": {"extractor": {"max_keypoints": 512}}}),
    )
    taught, _ = teach_route(cfg, tmp_path, "few", seed=3, progress=False)
    assert taught.teach_result.keyframes_with_points > 0
    with MapStore(taught.map_path) as store:
        structure = store.load_route(taught.route_name).structure
    assert structure["extractor_config"] == {"max_keypoints": 512}


@pytest.mark.slow
def test_a_walking_robots_camera_with_noise_and_blur_holds_a_short_route(tmp_path: Path):
    """The gait's pitch, roll and bob in teach and repeat, sensor noise and the blur of the camera's
    motion in repeat, and still no intervention: PnP solves for the body's tilt per frame (with the
    tilt pinned level, this route fails both turns, lost at the start)."""
    cfg = ScenarioConfig(
        town=TownConfig(blocks=4, block_m=12.0),
        route_length_m=60.0,
        min_turns=2,
        teach_conditions=parse_conditions("noon,gait"),
        repeat_conditions=parse_conditions("noon,gait,noise=4,motionblur"),
    )
    taught, _ = teach_route(cfg, tmp_path, "gait", seed=3, progress=False)
    log, _, _ = repeat_route(cfg, taught, RepeatSettings(), seed=3, progress=False)
    result = summarise(log, config=cfg.closed_loop)
    assert result.turns == 2 and result.turns_ok == 2
    assert result.interventions == 0, log.interventions
    assert result.collisions == 0 and log.completed
