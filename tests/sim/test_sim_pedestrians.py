"""Pedestrians are checked against the robot's footprint every tick, and a touch is an intervention."""

import numpy as np

from guidenav.eval.closed_loop.loop import _contact
from guidenav.sim.paths import Polyline
from guidenav.sim.pedestrians import PEDESTRIAN_RADIUS_M, Crowd
from guidenav.sim.world import TownConfig, generate_town

FOOTPRINT_M = 0.3


def _clear_spot(town) -> np.ndarray:
    """A point with nothing solid within 3 m, so only a pedestrian can be touched there."""
    for x in np.arange(0.0, town.extent_m, 0.5):
        for y in np.arange(0.0, town.extent_m, 0.5):
            if town.clearance(np.array([[x, y]]))[0] > 3.0:
                return np.array([x, y])
    raise AssertionError("no clear spot in the test town")


def test_contact_is_an_overlap_of_the_two_footprints():
    crowd = Crowd(Polyline(np.array([[0.0, 0.0], [50.0, 0.0]])), 3, seed=1)
    assert crowd.positions(2.0).shape == (3, 2)
    walkers = np.array([[10.0, 0.0], [20.0, 0.0], [30.0, 0.0]])
    reach = FOOTPRINT_M + PEDESTRIAN_RADIUS_M
    assert crowd.contact(walkers, 20.0 + reach - 0.01, 0.0, FOOTPRINT_M) == 1
    assert crowd.contact(walkers, 20.0, reach + 0.01, FOOTPRINT_M) is None
    assert crowd.contact(np.zeros((0, 2)), 0.0, 0.0, FOOTPRINT_M) is None


def test_the_closed_loop_counts_a_pedestrian_touch_and_names_it():
    town = generate_town(TownConfig(seed=1, blocks=4, block_m=12.0))
    spot = _clear_spot(town)
    line = Polyline(np.array([spot - [10.0, 0.0], spot + [10.0, 0.0]]))
    crowd = Crowd(line, 2, seed=4, side_offset_m=0.0)
    walkers = crowd.positions(0.0)
    walkers[0] = spot + [0.4, 0.0]  # within 0.55 m of the robot at the spot
    walkers[1] = spot + [5.0, 0.0]
    assert _contact(town, crowd, walkers, *spot, FOOTPRINT_M) == ("pedestrian", "pedestrian 0")
    walkers[0] = spot + [0.6, 0.0]
    assert _contact(town, crowd, walkers, *spot, FOOTPRINT_M) == (None, "")
    assert _contact(town, None, None, *spot, FOOTPRINT_M) == (None, "")


def test_a_static_obstacle_is_a_collision_with_the_prop_named():
    town = generate_town(TownConfig(seed=1, blocks=4, block_m=12.0))
    prop = next(p for p in town.props if p.solid)
    kind, what = _contact(town, None, None, prop.x, prop.y, FOOTPRINT_M)
    assert (kind, what) == ("collision", town.collision(prop.x, prop.y, FOOTPRINT_M).kind)
