"""Closed-loop evaluation in the simulator: the repeat loop run against the simulated world
(``guidenav.sim``: the town, the robot, the camera, the trainer), with its metrics, reports and
scenarios."""
