"""Control: the PD path follower that turns short-term goals into ``(v, w)`` (thesis 4.6).

:class:`PDFollower` is the thesis's law for one goal; :class:`GoalTracker` follows a whole
goal sequence with it, turning on the spot first when the path heads far off the robot's
heading (:class:`RotateToHeading`).
"""

from trajslam_bench.control.pd import MAX_V, MAX_W, PDFollower, PDGains, pd_law
from trajslam_bench.control.tracking import GoalTracker, RotateToHeading

__all__ = ["PDFollower", "PDGains", "pd_law", "MAX_V", "MAX_W", "GoalTracker", "RotateToHeading"]
