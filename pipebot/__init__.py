"""pipebot: mission planner and simulator for in-pipe inspection robots.

Importing pipebot is cheap and has no side effects; heavy modules (scipy, control, rerun)
are imported only by the code paths that need them.
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
