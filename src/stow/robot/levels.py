"""The difficulty levels of a pick trial, like the paper's: a few objects, a packed bin (or table),
and a packed one rearranged between snapshots by the generator's events (moves, flips, removals,
the arm in view)."""

from __future__ import annotations

from dataclasses import dataclass

from stow.names import chosen
from stow.sim.protocols import EventRates

NO_EVENTS = EventRates(move=0.0, flip=0.0, insert=1.0, remove=0.0, occlude=0.0)


@dataclass(frozen=True)
class Level:
    name: str
    objects: dict[str, int]  # per scene: objects placed on the table; a shelf bin's capacity
    extra_frames: dict[str, int]  # per scene: snapshots after the last placement, rearrangement only
    rates: EventRates  # between snapshots; a new object is stowed into the bin whenever it has room

    def frames(self, scene: str) -> int:
        return self.objects[scene] + self.extra_frames[scene]


LEVELS = {level.name: level for level in (
    Level("few", {"tabletop": 3, "shelf": 3}, {"tabletop": 0, "shelf": 0}, NO_EVENTS),
    Level("packed", {"tabletop": 10, "shelf": 5}, {"tabletop": 0, "shelf": 0}, NO_EVENTS),
    # the tabletop's is the generator's protocol: 10 objects added in 15 frames
    Level("rearranged", {"tabletop": 10, "shelf": 5}, {"tabletop": 5, "shelf": 3}, EventRates(insert=1.0)),
)}


def parse_levels(text: str | None) -> list[Level]:
    """A comma-separated list of level names (None or 'all' = every level), in the order given."""
    if text is None or text == "all":
        return list(LEVELS.values())
    return chosen(text, LEVELS, "--level", also=" or all")
