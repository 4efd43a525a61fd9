"""XFeat's network alone on each runtime (ONNX Runtime, torch, OpenVINO when installed):
``python bench/network.py --json OUT``."""

import sys

from guidenav.eval.benchmarks.network import main

if __name__ == "__main__":
    sys.exit(main())
