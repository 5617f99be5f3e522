"""What touches what in the simulated hand: the pairs of its parts in contact now."""

from __future__ import annotations


def touching_parts(model, data) -> tuple[tuple[str, str], ...]:
    """Sorted, distinct pairs of body names in contact with each other, contacts with the world (floor) left out."""
    pairs = set()
    for contact in data.contact[: data.ncon]:
        bodies = sorted(model.body(model.geom_bodyid[geom]).name for geom in (contact.geom1, contact.geom2))
        if "world" not in bodies:
            pairs.add(tuple(bodies))
    return tuple(sorted(pairs))


def touching_digits(model, data) -> set[str]:
    """The digits (and "palm") with a part in contact with another part of the hand."""
    return {body.split("_")[0] for pair in touching_parts(model, data) for body in pair}
