"""A short simulated route, taught from its MCAP bag and repeated closed-loop through RepeatPipeline."""

from pathlib import Path

import pytest

from guidenav.eval.closed_loop.metrics import summarise
from guidenav.eval.closed_loop.scenario import ScenarioConfig, repeat_route, teach_route
from guidenav.runtime.pipeline import RepeatSettings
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
    log, _, _ = repeat_route(cfg, taught, RepeatSettings(), seed=3, progress=False)
    result = summarise(log, config=cfg.closed_loop)
    # The route-frame stack ran: PnP fixes against the taught points, not the two-view fallback.
    fixes = list(log.ticks["fix"])
    assert fixes.count("pnp") > 0.5 * len(fixes), {k: fixes.count(k) for k in set(fixes)}
    assert result.turns == 2
    assert result.interventions == 0, log.interventions
    assert result.collisions == 0
    assert result.turns_ok == 2
    assert log.completed
