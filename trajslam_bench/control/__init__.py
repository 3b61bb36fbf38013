"""Control: the PD path follower that turns short-term goals into ``(v, w)`` (thesis 4.6)."""

from trajslam_bench.control.pd import PDFollower, PDGains

__all__ = ["PDFollower", "PDGains"]
