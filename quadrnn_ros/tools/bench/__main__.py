"""``python -m quadrnn_ros.tools.bench``: the same as ``python -m quadrnn_ros bench``."""

import sys

from quadrnn_ros.tools.bench.runner import main

sys.exit(main())
