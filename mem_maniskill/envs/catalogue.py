"""Object catalogue: the 14 semantic classes of shelf items, as procedural shapes.

No meshes can be downloaded, so each class is a box, an upright cylinder, or a compound
(body + neck) with the real dimensions of a common grocery/YCB item, and one colour.
Semantic label table (the one place it is defined):

    0  background (shelf, floor, free space)
    1..14  the classes below, in order
    IGNORE_LABEL (-1): pixels of the robot itself; fusion skips them
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

BACKGROUND_LABEL = 0
IGNORE_LABEL = -1


@dataclass(frozen=True)
class Part:
    """One convex primitive of an object, in the object frame (z up, origin on the base).

    kind: "box" (size = full x, y, z extents) or "cylinder" (size = diameter, diameter, height;
    axis along z). offset: position of the part's centre in the object frame.
    """

    kind: str
    size: tuple[float, float, float]
    offset: tuple[float, float, float]

    def scaled(self, scale: tuple[float, float, float]) -> Part:
        """The part stretched per axis of the object frame (size and offset). A cylinder stays
        round: its diameter scales by the geometric mean of the x and y factors."""
        sx, sy, sz = scale
        if self.kind == "cylinder":
            sx = sy = math.sqrt(sx * sy)
        x, y, z = self.size
        ox, oy, oz = self.offset
        return Part(self.kind, (x * sx, y * sy, z * sz), (ox * sx, oy * sy, oz * sz))


@dataclass(frozen=True)
class ObjectClass:
    """A semantic class: its label id, colour (RGB in [0, 1]), density and parts."""

    name: str
    label: int
    color: tuple[float, float, float]
    parts: tuple[Part, ...]
    density: float = 400.0

    @property
    def height(self) -> float:
        return max(p.offset[2] + p.size[2] / 2 for p in self.parts)

    @property
    def footprint(self) -> tuple[float, float]:
        """Full x, y extent of the base part (the part resting on the board)."""
        return self.parts[0].size[0], self.parts[0].size[1]

    @property
    def footprint_area(self) -> float:
        base = self.parts[0]
        if base.kind == "cylinder":
            return math.pi * (base.size[0] / 2) ** 2
        return base.size[0] * base.size[1]

    def scaled(self, scale: tuple[float, float, float]) -> ObjectClass:
        """An instance of the class with every part scaled by `scale` (x, y, height factors)."""
        return replace(self, parts=tuple(p.scaled(scale) for p in self.parts))

    @property
    def is_large(self) -> bool:
        """Tall items occlude; the scene generator keeps them to the front of the shelf. A
        property of the class (its catalogue height), not of a scaled instance."""
        return self.height >= 0.14


def _box(x: float, y: float, z: float) -> tuple[Part, ...]:
    return (Part("box", (x, y, z), (0.0, 0.0, z / 2)),)


def _can(diameter: float, h: float) -> tuple[Part, ...]:
    return (Part("cylinder", (diameter, diameter, h), (0.0, 0.0, h / 2)),)


def _bottle(body: tuple[float, float, float], neck_d: float, neck_h: float, round_body: bool):
    kind = "cylinder" if round_body else "box"
    bx, by, bz = body
    return (
        Part(kind, body, (0.0, 0.0, bz / 2)),
        Part("cylinder", (neck_d, neck_d, neck_h), (0.0, 0.0, bz + neck_h / 2)),
    )


# Dimensions in metres (YCB object set and common grocery items, trimmed to fit the
# 0.26 m compartment height).
CATALOGUE: tuple[ObjectClass, ...] = (
    ObjectClass("cracker_box", 1, (0.84, 0.15, 0.16), _box(0.160, 0.060, 0.210), 350.0),
    ObjectClass("sugar_box", 2, (1.0, 0.73, 0.47), _box(0.090, 0.038, 0.175), 500.0),
    ObjectClass("gelatin_box", 3, (0.89, 0.47, 0.76), _box(0.085, 0.073, 0.028), 500.0),
    ObjectClass("pudding_box", 4, (0.55, 0.34, 0.29), _box(0.110, 0.089, 0.035), 500.0),
    ObjectClass("potted_meat_can", 5, (0.12, 0.47, 0.71), _box(0.100, 0.050, 0.083), 800.0),
    ObjectClass("tomato_soup_can", 6, (0.68, 0.78, 0.91), _can(0.066, 0.101), 900.0),
    ObjectClass("master_chef_can", 7, (0.17, 0.63, 0.17), _can(0.102, 0.140), 700.0),
    ObjectClass("chips_can", 8, (1.0, 0.5, 0.05), _can(0.075, 0.250), 300.0),
    ObjectClass(
        "mustard_bottle", 9, (0.95, 0.85, 0.1), _bottle((0.095, 0.058, 0.150), 0.030, 0.040, False)
    ),
    ObjectClass(
        "bleach_bottle", 10, (0.09, 0.75, 0.81), _bottle((0.100, 0.065, 0.190), 0.036, 0.045, False)
    ),
    ObjectClass("cereal_box", 11, (0.58, 0.4, 0.74), _box(0.190, 0.065, 0.240), 250.0),
    ObjectClass(
        "milk_carton", 12, (0.97, 0.97, 0.97), _bottle((0.095, 0.095, 0.190), 0.030, 0.030, False)
    ),
    ObjectClass("tuna_can", 13, (0.5, 0.5, 0.5), _can(0.085, 0.033), 900.0),
    ObjectClass(
        "juice_bottle", 14, (0.6, 0.7, 0.2), _bottle((0.070, 0.070, 0.170), 0.030, 0.040, True)
    ),
)

NUM_CLASSES = 1 + len(CATALOGUE)
"""Semantic labels including background (15)."""

CLASS_NAMES: tuple[str, ...] = ("background",) + tuple(c.name for c in CATALOGUE)

# Colour per label for plots; background is dark grey.
LABEL_COLORS: tuple[tuple[float, float, float], ...] = ((0.18, 0.18, 0.18),) + tuple(
    c.color for c in CATALOGUE
)


def object_class(key: int | str) -> ObjectClass:
    """Look a class up by label id (1..14) or name; raises ValueError for unknown keys."""
    for c in CATALOGUE:
        if c.label == key or c.name == key:
            return c
    raise ValueError(
        f"unknown object class {key!r}; allowed labels 1..{len(CATALOGUE)} or names "
        f"{[c.name for c in CATALOGUE]}"
    )
