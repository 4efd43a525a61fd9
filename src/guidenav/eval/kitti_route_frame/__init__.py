"""``guidenav eval route-frame``: the route-frame estimator on real images (KITTI excerpts).

Protocol, per KITTI sequence:

- Teach: the even frames are the keyframes. Their teach odometry is the ground truth made
  worse: a distance (scale) error of 2 % and a yaw drift of 0.5 deg per metre driven, each
  with a seeded sign, integrated step by step (so the drift also bends the positions). The
  teach-time structure (``mapping.structure.build_structure``) turns the keyframes into metric
  3D points and visually refined path poses, with KITTI's camera 1.65 m above the road, level.
- Repeat: the odd frames. The repeat odometry is the ground truth with its own, independently
  drawn, errors of the same kind. The estimator starts at the keyframe nearest the first odd
  frame (what the coarse stage would give), is predicted by the repeat odometry between
  consecutive odd frames and corrected by each frame's measurement. The coarse stage that
  checks it (and restarts it after LOST) is an oracle here: the keyframe nearest the truth.
- Error per frame: the estimate in its nearest keyframe's frame (``pose_in_keyframe``)
  against the true pose of the odd frame in that keyframe's true frame: along-track = x,
  lateral = y, heading = yaw.
- Modes, in one run on the same features: ``pnp`` (the new estimator: PnP against the
  keyframes' 3D points), ``two_view`` (today's pose stage: the essential-matrix pose of one
  keyframe with its scale from the state) and ``odometry`` (for reference: dead reckoning
  with the repeat odometry from the coarse start, no measurement and no LOST check).
- Degraded queries (``--degrade``): the odd frames again in ``pnp`` mode, each level of
  ``eval.degradations`` applied to them (the keyframes untouched), on the same taught route.
- Settings: the repeat defaults, edited by ``--set KEY=VALUE`` in the sections the protocol
  reads (``pose``, ``measurement``, ``route_frame``), and the teach's structure defaults, edited
  by ``--teach-set structure.KEY=VALUE``; the mount is KITTI's.

Images: KITTI's 1241x376 frames are resized to 640 px wide (intrinsics scaled to match), the
keyframes then pass the map file's JPEG encoding (its quality, at this width), and the 3D points
its point encoding (by default no descriptors: repeat finds the points again by their keypoints),
so that the estimator sees what a map file gives back. The map stores keyframes at most 320 px
wide by default, but a 320x97 KITTI frame leaves the road and the façades a few pixels tall;
640x194 has about the pixel count of the simulator's 320x240 frames. ``--width`` changes it.

The modules: ``protocol`` (KITTI poses, the odometry noise, images and points as stored),
``run`` (one sequence taught and localized per mode), ``report`` (summaries and table rows) and
``command`` (the CLI).
"""
