"""Bytes and XFeat matches per keyframe-image encoding: ``python bench/keyframe_image_trial.py --json F``."""

import sys

from guidenav.eval.benchmarks.keyframe_image_trial import main

if __name__ == "__main__":
    sys.exit(main())
