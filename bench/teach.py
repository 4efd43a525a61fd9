"""Teach throughput per descriptor, MB per keyframe, and the map journal (rollback against WAL):
``python bench/teach.py --json OUT`` (``--journal-only`` for the journal comparison alone)."""

import sys

from guidenav.eval.benchmarks.teach import main

if __name__ == "__main__":
    sys.exit(main())
