"""Writing recordings: ROS 2 bags of a teach's frames, odometry and camera info (``teach --record``,
the simulator's teach runs), with the odometry's dead-reckoning noise model.

Kept apart from ``guidenav.sources``, where frames are read: every public module there is a
frame source, found by its scheme's name.
"""
