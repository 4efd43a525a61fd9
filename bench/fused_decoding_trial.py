"""XFeat's decoding inside the ONNX graph against numpy: ``python bench/fused_decoding_trial.py --json F``."""

import sys

from guidenav.eval.benchmarks.fused_decoding_trial import main

if __name__ == "__main__":
    sys.exit(main())
