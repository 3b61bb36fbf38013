"""``python -m trajslam_bench``: the ``trajslam-bench`` command line."""

import sys

from trajslam_bench.cli import main

if __name__ == "__main__":
    sys.exit(main())
