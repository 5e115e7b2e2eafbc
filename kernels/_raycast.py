"""First-hit ray queries; the implementation lives in :mod:`cartpipe.geometry.raycast`."""

from cartpipe.geometry.raycast import ORIGIN_BACKOFF_MM, RayCaster

__all__ = ["ORIGIN_BACKOFF_MM", "RayCaster"]
