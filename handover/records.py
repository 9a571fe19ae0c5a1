"""What goes into a handover engine and what comes out: a confirmed local track at one frame,
and the global ID a local track got."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Observation:
    """One confirmed local track at the current frame, in the ground frame."""

    local_id: int
    x: float
    y: float
    speed: float  # m/s
    heading: float  # radians, atan2(dy, dx)
    moving: bool = True
    heading_known: bool = True  # False on a track's first frame, before any motion estimate

    def moved(self, x: float, y: float, heading: float) -> Observation:
        """This observation at another place and heading (``dataclasses.replace`` is ~10x
        slower, and a corrected frame moves every vehicle in view)."""
        return Observation(self.local_id, x, y, self.speed, heading, self.moving,
                           self.heading_known)


@dataclass(frozen=True)
class Assignment:
    """A local track got its global ID: handed over from ``upstream``, or minted (``None``);
    ``provisional``: the ID it showed until then (``handover.provisional``), if any, from
    ``provisional_since`` (data s; None: from ``t_entry``)."""

    local_id: int
    gid: str
    t_entry: float
    t_decided: float
    upstream: str | None
    cost: float
    provisional: str | None = None
    provisional_since: float | None = None
