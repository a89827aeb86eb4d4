import pytest
import torch

from deepv2cd.data import Clip, collate


def _clip(n=3, h=8, w=12, dense=True):
    return Clip(
        images=torch.rand(n, 3, h, w) * 255,
        intrinsics=torch.tensor([10.0, 10.0, 5.5, 3.5]),
        poses=torch.eye(4).repeat(n, 1, 1),
        depth=torch.where(torch.rand(h, w) > 0.5, torch.rand(h, w) * 10, torch.zeros(h, w)),
        depth_dense=torch.rand(h, w) if dense else None,
        meta={"dataset": "test"},
    )


def test_collate_stacks_and_keeps_meta():
    a, b = _clip(), _clip()
    batch = collate([a, b])
    assert batch.images.shape == (2, 3, 3, 8, 12)
    assert torch.equal(batch.depth[1], b.depth)
    assert torch.equal(batch.valid, batch.depth > 0)
    assert batch.meta == [{"dataset": "test"}, {"dataset": "test"}]
    assert batch.dynamic is None
    assert collate([_clip(), _clip(dense=False)]).depth_dense is None


def test_collate_rejects_mixed_sizes_and_empty():
    with pytest.raises(ValueError, match="differ"):
        collate([_clip(), _clip(h=10)])
    with pytest.raises(ValueError, match="empty"):
        collate([])


def test_bad_shapes_name_the_field():
    with pytest.raises(ValueError, match="depth: expected shape"):
        Clip(torch.zeros(3, 3, 8, 12), torch.tensor([1.0, 1, 1, 1]), torch.eye(4).repeat(3, 1, 1), torch.zeros(8, 11))
    with pytest.raises(ValueError, match="poses: expected shape"):
        Clip(torch.zeros(3, 3, 8, 12), torch.tensor([1.0, 1, 1, 1]), torch.eye(4).repeat(2, 1, 1), torch.zeros(8, 12))


def test_to_device_copies():
    c = _clip()
    d = c.to("cpu")
    assert d is not c and torch.equal(d.images, c.images)
