"""GuideNav's bag and DDS graph as mcap-ros2-support and the Cyclone CLI read them:
``python bench/ros_tools.py --bag demo_out/demo_teach --map demo_out/routes.gnav --json OUT``."""

import sys

from guidenav.eval.benchmarks.ros_tools import main

if __name__ == "__main__":
    sys.exit(main())
