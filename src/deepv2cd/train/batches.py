"""Step-indexed batches: which clips a step trains on, and the seed of each random draw.

Every draw is a pure function of ``(seed, stage, step, rank, slot)`` (:func:`mix_seed`), so a
resumed run sees exactly the clips and augmentations an uninterrupted one would.
"""

from __future__ import annotations

import torch
from torch.utils.data import Dataset, DistributedSampler

from .augment import augment_clip
from .config import TrainConfig


class StepClips(Dataset):
    """Yields augmented clips for ``(index, step, slot)`` requests: augmentation seeded per request."""

    def __init__(self, dataset: Dataset, config: TrainConfig, stage_index: int, rank: int):
        self.dataset = dataset
        self.config = config
        self.stage_index = stage_index
        self.rank = rank

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, request: tuple[int, int, int]):
        index, step, slot = request
        gen = torch.Generator().manual_seed(mix_seed(self.config.seed, self.stage_index, step, self.rank, slot, 1))
        return augment_clip(self.dataset[index], self.config.augment, gen)


class StepBatches:
    """Batches of ``(index, step, slot)`` for steps ``start..stop`` of a stage, epoch by epoch."""

    def __init__(self, sampler: DistributedSampler, batch_size: int, start: int, stop: int):
        self.sampler = sampler
        self.batch_size = batch_size
        self.start, self.stop = start, stop
        self.per_epoch = len(sampler) // batch_size
        if self.per_epoch == 0:
            raise ValueError(f"the training split has {len(sampler)} clips per process, fewer than batch_size "
                             f"{batch_size}")

    def __len__(self) -> int:
        return self.stop - self.start

    def __iter__(self):
        epoch, order = None, None
        for step in range(self.start, self.stop):
            e = step // self.per_epoch
            if e != epoch:
                epoch = e
                self.sampler.set_epoch(e)
                order = list(self.sampler)
            pos = (step % self.per_epoch) * self.batch_size
            yield [(order[pos + k], step, k) for k in range(self.batch_size)]


def mix_seed(*values: int) -> int:
    """A 63-bit seed from several integers (splitmix-style), stable across runs and platforms."""
    h = 0x9E3779B97F4A7C15
    for v in values:
        h ^= (int(v) + 0x9E3779B97F4A7C15 + (h << 6) + (h >> 2)) & 0xFFFFFFFFFFFFFFFF
        h = (h * 0xBF58476D1CE4E5B9) & 0xFFFFFFFFFFFFFFFF
    return h & 0x7FFFFFFFFFFFFFFF
