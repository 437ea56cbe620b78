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
        return _primitive_distance(local, self.size.float() / 2, self.kind)

    def clearance(self, centers: torch.Tensor, radii: torch.Tensor) -> torch.Tensor:
        """Distance [..., S, K] between spheres (centres [..., S, 3], radii [S]) and obstacles."""
        return self.signed_distance(centers) - radii[:, None]

    def within(self, centers: torch.Tensor, radii: torch.Tensor, margin: float) -> torch.Tensor:
        """[..., S, K]: sphere (centres [..., S, 3], radii [S]) closer than `margin` to obstacle.

        Equal to `clearance(...) < margin`, but only pairs whose bounding spheres come that
        close get the exact distance (most pairs of a collision check are far apart).
        """
        k_all = len(self.kind)
        flat = centers.reshape(-1, 3).float()
        r = radii.float().repeat(flat.shape[0] // max(len(radii), 1))
        bound = self.size.float().norm(dim=-1) / 2
        trans = self.pose[:, :3, 3].float()
        rough = torch.cdist(flat, trans) - bound - r[:, None]
        i, k = torch.nonzero(rough < margin, as_tuple=True)
        out = torch.zeros(flat.shape[0], k_all, dtype=torch.bool, device=flat.device)
        if len(i):
            rot = self.pose[k, :3, :3].float()
            local = ((flat[i] - trans[k])[:, None, :] @ rot)[:, 0]
            d = _primitive_distance(local, self.size[k].float() / 2, self.kind[k]) - r[i]
            out[i, k] = d < margin
        return out.view(*centers.shape[:-1], k_all)


def _primitive_distance(
    local: torch.Tensor, half: torch.Tensor, kind: torch.Tensor
) -> torch.Tensor:
    """Signed distance of points in each primitive's frame (boxes and z-axis cylinders)."""
    q = local.abs() - half
    box = q.clamp(min=0).norm(dim=-1) + q.max(dim=-1).values.clamp(max=0)
    radial = local[..., :2].norm(dim=-1) - half[..., 0]
    axial = local[..., 2].abs() - half[..., 2]
    d2 = torch.stack([radial, axial], dim=-1)
    cyl = d2.clamp(min=0).norm(dim=-1) + d2.max(dim=-1).values.clamp(max=0)
    return torch.where(kind == CYLINDER, cyl, box)
