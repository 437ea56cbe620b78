"""Observation: one batched camera frame as arrays (the mapping layer never sees SAPIEN)."""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass
class Observation:
    """A batch of depth frames with per-pixel semantic labels.

    depth: [B, H, W] metres along the optical axis, 0 where there is no return.
    labels: [B, H, W] int64 class ids; 0 background, 1..C-1 object classes, -1 ignore (robot).
    intrinsics: [B, 3, 3] pinhole K (OpenCV convention).
    cam_to_world: [B, 4, 4] OpenCV camera frame (x right, y down, z forward) to world.
    """

    depth: torch.Tensor
    labels: torch.Tensor
    intrinsics: torch.Tensor
    cam_to_world: torch.Tensor

    def __post_init__(self) -> None:
        if self.depth.ndim != 3:
            raise ValueError(f"depth: expected [B, H, W], got shape {tuple(self.depth.shape)}")
        b, h, w = self.depth.shape
        if tuple(self.labels.shape) != (b, h, w):
            raise ValueError(f"labels: shape {tuple(self.labels.shape)} != depth's {(b, h, w)}")
        if tuple(self.intrinsics.shape) != (b, 3, 3):
            raise ValueError(
                f"intrinsics: expected [{b}, 3, 3], got {tuple(self.intrinsics.shape)}"
            )
        if tuple(self.cam_to_world.shape) != (b, 4, 4):
            raise ValueError(
                f"cam_to_world: expected [{b}, 4, 4], got {tuple(self.cam_to_world.shape)}"
            )
        for name in ("depth", "intrinsics", "cam_to_world"):
            if not torch.isfinite(getattr(self, name)).all():
                raise ValueError(f"{name}: contains NaN or inf")
        if (self.depth < 0).any():
            raise ValueError("depth: negative values (use 0 for no return)")

    @classmethod
    def from_frame(
        cls, frame: dict[str, torch.Tensor], device: torch.device | str = "cpu"
    ) -> Observation:
        """From a dict with `depth`, `labels`, `intrinsics`, `cam_to_world` (extra keys ignored),
        e.g. `MEMShelfEnv.camera_frame()`."""
        return cls(*(frame[k] for k in ("depth", "labels", "intrinsics", "cam_to_world"))).to(
            device
        )

    @property
    def batch_size(self) -> int:
        return self.depth.shape[0]

    def to(self, device: torch.device | str) -> Observation:
        return Observation(
            *(t.to(device) for t in (self.depth, self.labels, self.intrinsics, self.cam_to_world))
        )
