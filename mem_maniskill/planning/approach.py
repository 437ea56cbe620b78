"""A push's way in and out, checked against the map: only the stroke should touch anything.

The gripper enters the shelf in a straight line from in front of it to the push's start and
leaves the same way after backing off the stroke (`geometry.push.approach_corridors`); what
its body brushes on those paths is physics, and it is what no post-push prediction expects:
on the way in it shoves the front objects sideways before the stroke begins. With `check`
on, a candidate whose corridors cross more than a few of the map's object cells (a column
whose highest expected occupancy is above `occupied` and whose label is not background) is
not proposed. The check reads the robot's own map only; the stroke's own path
(`_stroke_cells`) does not count. It is off by default: on the validation scenes
(`tasks/benchmark/val_informed.yaml`) the pushes it leaves moved far less and knocked
nothing over, but revealed too little for the paper's selector to choose them.

In a packed shelf most of what a push moves is neither on its way in nor in the stroke's
band: the pushed object shoves its neighbours, and they theirs. With `clear_ahead` on, a
candidate is not proposed when its rigid prediction (`mapping.push_prior.rigid_push`, what
the push model corrects) carries an object onto more than a few cells of another object
of the map: a push into free space is one whose outcome the map can follow.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from mem_maniskill.geometry.push import PushConfig, approach_corridors
from mem_maniskill.geometry.shelf import ShelfGeometry
from mem_maniskill.mapping.belief import Belief
from mem_maniskill.mapping.grid import GridSpec
from mem_maniskill.mapping.push_prior import rigid_push
from mem_maniskill.mapping.swept import inside_polygon
from mem_maniskill.planning.pushes import Push


@dataclass(frozen=True)
class ApproachConfig:
    """Which push candidates' ways in and out are clear enough (`approach_clear`)."""

    check: bool = False
    """True: candidates whose corridors cross the map's objects are not proposed. False (the
    paper's pushes): every candidate's way in and out counts as clear, and what the arm
    brushes on them is physics."""
    occupied: float = 0.5
    """A column is an object's when its highest expected occupancy exceeds this."""
    max_cells: int = 3
    """Object cells the corridors may cross: the map's fuzzy edges, not an object."""
    pad: float = 0.0
    """The corridors grown by this much on every side (m)."""
    clear_ahead: bool = False
    """True: candidates whose rigid prediction moves an object onto another object's cells
    (`ahead_clear`) are not proposed either."""
    max_ahead_cells: int = 3
    """Cells of other objects the rigidly moved objects may cover."""

    def validate(self, prefix: str = "approach.") -> None:
        if not 0.0 < self.occupied < 1.0:
            raise ValueError(f"{prefix}occupied={self.occupied}: allowed (0, 1)")
        for name in ("max_cells", "max_ahead_cells"):
            if getattr(self, name) < 0:
                raise ValueError(f"{prefix}{name}={getattr(self, name)}: must be >= 0")
        if not 0.0 <= self.pad <= 0.1:
            raise ValueError(f"{prefix}pad={self.pad}: allowed [0, 0.1] m")


def object_columns(belief: Belief, occupied: float) -> torch.Tensor:
    """[X, Y] bool: the columns of batch element 0 the map holds an object in."""
    p = belief.occupancy_prob()[0].amax(dim=-1)
    return (p > occupied) & (belief.semantic_map()[0] != 0)


def approach_clear(
    belief: Belief,
    grid: GridSpec,
    pushes: list[Push],
    push_config: PushConfig,
    shelf: ShelfGeometry,
    cfg: ApproachConfig,
) -> list[bool]:
    """Whether each push's corridors in and out (at its first entry heading, roll 0) cross at
    most `cfg.max_cells` of the map's object columns outside the stroke's own path (with
    `cfg.check`), and its rigid prediction covers at most `cfg.max_ahead_cells` of other
    objects' columns (with `cfg.clear_ahead`)."""
    out = [True] * len(pushes)
    if cfg.check and pushes:
        out = _corridors_clear(belief, grid, pushes, push_config, shelf, cfg)
    if cfg.clear_ahead:
        ahead = ahead_clear(belief, grid, pushes, push_config, shelf, cfg)
        out = [a and b for a, b in zip(out, ahead)]
    return out


def ahead_clear(
    belief: Belief,
    grid: GridSpec,
    pushes: list[Push],
    push_config: PushConfig,
    shelf: ShelfGeometry,
    cfg: ApproachConfig,
) -> list[bool]:
    """Whether the rigid prediction of each push (at its first entry heading, roll 0) leaves
    every other object where it is: at most `cfg.max_ahead_cells` of the map's object
    columns take another label (an object moved onto them)."""
    before = object_columns(belief, cfg.occupied)
    labels = belief.semantic_map()[0]
    out = []
    for p in pushes:
        after = rigid_push(belief, p.predicted_swept(push_config, shelf), grid)
        covered = before & object_columns(after, cfg.occupied) & (after.semantic_map()[0] != labels)
        out.append(int(covered.sum()) <= cfg.max_ahead_cells)
    return out


def _corridors_clear(
    belief: Belief,
    grid: GridSpec,
    pushes: list[Push],
    push_config: PushConfig,
    shelf: ShelfGeometry,
    cfg: ApproachConfig,
) -> list[bool]:
    """`approach_clear`'s corridor test of each push."""
    objects = object_columns(belief, cfg.occupied).cpu()
    centres = grid.centers()[:, :, 0, :2]
    out = []
    for p in pushes:
        entry, leave = approach_corridors(
            p.start, p.end, p.predicted_yaw(push_config), 0, push_config, shelf
        )
        crossed = inside_polygon(centres, entry, cfg.pad) | inside_polygon(centres, leave, cfg.pad)
        stroke = _stroke_cells(p, push_config, centres)
        out.append(int((crossed & objects & ~stroke).sum()) <= cfg.max_cells)
    return out


def _stroke_cells(p: Push, push_config: PushConfig, centres: torch.Tensor) -> torch.Tensor:
    """[X, Y] bool: the cells within half the tool's width of the stroke's line, from its
    start to its end plus the finger tips: the object the push is for lies there."""
    s = torch.tensor(p.start, dtype=torch.float32)
    d = torch.tensor(p.direction, dtype=torch.float32)
    rel = centres - s
    along = rel @ d
    side = (rel @ torch.stack([-d[1], d[0]])).abs()
    reach = p.length + push_config.tool_ahead
    return (along >= 0) & (along <= reach) & (side <= push_config.tool_width / 2)
