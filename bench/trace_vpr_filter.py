"""One eval vpr row traced per query (where the filter misses, the scale it believes):
``python bench/trace_vpr_filter.py --dataset corridor --mismatch 0.1 --sign -1 --json OUT``."""

import sys

from guidenav.eval.benchmarks.trace_vpr_filter import main

if __name__ == "__main__":
    sys.exit(main())
