"""One route of ``guidenav sim eval`` traced per tick, as JSON:
``python bench/trace_sim_route.py --route 1 --from-m 225 --to-m 246 --json OUT``."""

import sys

from guidenav.eval.benchmarks.trace_sim_route import main

if __name__ == "__main__":
    sys.exit(main())
