"""One simulated wrong-route case traced per frame, as JSON:
``python bench/trace_wrong_route.py --map-route 6 --frames-route 7 --json OUT``."""

import sys

from guidenav.eval.benchmarks.trace_wrong_route import main

if __name__ == "__main__":
    sys.exit(main())
