"""Turns proposed at teach time against the simulator's corners:
``python bench/turn_proposals.py --work-dir DIR --json OUT`` (DIR from ``sim eval --work-dir``)."""

import sys

from guidenav.eval.benchmarks.turn_proposals import main

if __name__ == "__main__":
    sys.exit(main())
