"""Collision world: boxes and upright cylinders, queried with spheres (signed distances).

Holds the static shelf and pedestal and the current object parts; `clearance` gives, per
query and sphere, the distance to the nearest obstacle surface minus the sphere radius.
Batched torch, so whole joint paths are checked in one call.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

BOX, CYLINDER = 0, 1


@dataclass
class CollisionWorld:
    """Obstacles: kind [K] (BOX/CYLINDER), pose [K, 4, 4] world-from-part, size [K, 3] full
    extents (cylinder: d, d, h, axis along local z), group [K] names' index, names."""

    kind: torch.Tensor
    pose: torch.Tensor
    size: torch.Tensor
    group: torch.Tensor
    names: tuple[str, ...]

    @classmethod
    def concat(cls, worlds: list[CollisionWorld]) -> CollisionWorld:
        names: list[str] = []
        groups = []
        for w in worlds:
            groups.append(w.group + len(names))
            names += list(w.names)
        return cls(
            torch.cat([w.kind for w in worlds]),
            torch.cat([w.pose for w in worlds]),
            torch.cat([w.size for w in worlds]),
            torch.cat(groups),
            tuple(names),
        )

    def without(self, *names: str) -> CollisionWorld:
        """The same world minus the obstacles of the named groups."""
        drop = torch.tensor([n in names for n in self.names], device=self.group.device)
        keep = ~drop[self.group]
        return CollisionWorld(
            self.kind[keep], self.pose[keep], self.size[keep], self.group[keep], self.names
        )

    def to(self, device: torch.device | str) -> CollisionWorld:
        return CollisionWorld(
            self.kind.to(device),
            self.pose.to(device),
            self.size.to(device),
            self.group.to(device),
            self.names,
        )

    def signed_distance(self, points: torch.Tensor) -> torch.Tensor:
        """Signed distance [..., K] from points [..., 3] to every obstacle (negative inside)."""
        rot = self.pose[:, :3, :3].float()
        trans = self.pose[:, :3, 3].float()
        local = torch.einsum("...kj,kji->...ki", points[..., None, :] - trans, rot)
        half = self.size.float() / 2
        q = local.abs() - half
        box = q.clamp(min=0).norm(dim=-1) + q.max(dim=-1).values.clamp(max=0)
        radial = local[..., :2].norm(dim=-1) - half[:, 0]
        axial = local[..., 2].abs() - half[:, 2]
        d2 = torch.stack([radial, axial], dim=-1)
        cyl = d2.clamp(min=0).norm(dim=-1) + d2.max(dim=-1).values.clamp(max=0)
        return torch.where(self.kind == CYLINDER, cyl, box)

    def clearance(self, centers: torch.Tensor, radii: torch.Tensor) -> torch.Tensor:
        """Distance [..., S, K] between spheres (centres [..., S, 3], radii [S]) and obstacles."""
        return self.signed_distance(centers) - radii[:, None]
