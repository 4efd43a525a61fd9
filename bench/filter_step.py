"""The odometry filter's step per route length, with and without scale hypotheses:
``python bench/filter_step.py --json OUT``."""

import sys

from guidenav.eval.benchmarks.filter_step import main

if __name__ == "__main__":
    sys.exit(main())
