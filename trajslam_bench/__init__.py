"""trajslam-bench: a MuJoCo-physics benchmark suite for learned active-SLAM exploration."""

import os as _os

# dm_control probes an OpenGL backend on import; the suite renders top-down with OpenCV,
# so say there is none unless the user chose one.
_os.environ.setdefault("MUJOCO_GL", "disable")

__version__ = "0.1.0"
