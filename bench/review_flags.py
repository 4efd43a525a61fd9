"""How far the review page's "blurred" flag sits from natural sharpness variation:
``python bench/review_flags.py [--map FILE --route R] --json OUT``."""

import sys

from guidenav.eval.benchmarks.review_flags import main

if __name__ == "__main__":
    sys.exit(main())
