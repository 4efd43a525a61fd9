"""Wrong-route traces as a picture: ``python bench/plot_wrong_route_trace.py TRACE.json ... --out PNG``."""

import sys

from guidenav.eval.benchmarks.plot_wrong_route_trace import main

if __name__ == "__main__":
    sys.exit(main())
