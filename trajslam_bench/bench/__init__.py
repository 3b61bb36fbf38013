"""Scoring and diagnostics built on the episode runner."""
