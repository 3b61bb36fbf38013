"""``python -m trajslam_bench.cli``: the ``trajslam-bench`` command line."""

import sys

from trajslam_bench.cli import main

sys.exit(main())
