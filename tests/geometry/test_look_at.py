"""Look-at poses: an orthonormal, upright camera frame at the position, x along the ray."""

import pytest
import torch

from mem_maniskill.geometry.camera import look_at_pose, validate_look_at


def test_look_at_pose_is_upright_and_points_at_the_target():
    pos = torch.tensor([[0.2, 0.5, 0.2], [-0.3, 0.4, 0.1]])
    tgt = torch.tensor([[-0.1, 0.9, 0.05], [0.0, 0.9, 0.1]])
    pose = look_at_pose(pos, tgt)
    rot = pose[:, :3, :3]
    assert torch.allclose(rot.transpose(1, 2) @ rot, torch.eye(3).expand(2, 3, 3), atol=1e-6)
    assert torch.allclose(torch.linalg.det(rot), torch.ones(2), atol=1e-6)
    ray = (tgt - pos) / (tgt - pos).norm(dim=-1, keepdim=True)
    assert torch.allclose(rot[:, :, 0], ray, atol=1e-6)
    assert (rot[:, 2, 2] > 0).all() and rot[:, 2, 1].abs().max() < 1e-6  # y horizontal, z up
    assert torch.equal(pose[:, :3, 3], pos)


@pytest.mark.parametrize(
    ("position", "target", "field"),
    [
        ([[0.0, 0.5, 0.2]], [[0.0, 0.52, 0.2]], "at least 0.05 m"),
        ([[0.0, 0.5, 0.2]], [[0.0, 0.5, 0.0]], "vertical"),
        ([[float("nan"), 0.5, 0.2]], [[0.0, 0.9, 0.0]], "position"),
        ([[0.0, 0.5]], [[0.0, 0.9]], "shape"),
    ],
)
def test_validate_look_at_rejects_bad_views(position, target, field):
    with pytest.raises(ValueError, match=field):
        validate_look_at(torch.tensor(position), torch.tensor(target))
