"""The training data pipeline: one split of the exported dataset (``DIR/yolo/<split>``) as a torch Dataset.

Each item is ``(image, labels)``: the letterboxed image, float32 (3, H, W) RGB in 0..1 (the model's input, as
``dolo.model.onnx_export`` documents it), and its label rows (N, 10), ``dolo.train.augment.LABEL_COLUMNS``,
boxes normalised to the letterboxed input. Reading, flipping and letterboxing are ``dolo.train.labels.prepare``.

The horizontal flip (train only, probability ``flip_p``) is decided per item from ``(seed, epoch, index)``
alone, so an epoch is the same for a given seed and epoch number whatever the order, batch size or workers.
``collate`` gives ``(images (B, 3, H, W), targets (M, 11))`` for ``dolo.train.loss.DoloLoss``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterator, Optional, Sequence

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, Sampler

from dolo.train import labels as labels_mod
from dolo.train.loss import labels_to_targets

TRAIN_SPLIT = "train"


def split_dir(dataset_dir: Path, split: str) -> Path:
    """``DIR/yolo/<split>``; accepts DIR itself or DIR/yolo."""
    dataset_dir = Path(dataset_dir)
    root = dataset_dir if dataset_dir.name == "yolo" else dataset_dir / "yolo"
    return root / split


class DoloDataset(Dataset):
    """One exported split. ``flip_p`` defaults to 0.5 for the train split and 0 for any other."""

    def __init__(self, split_path: Path, input_hw: tuple[int, int] = (256, 320), flip_p: Optional[float] = None,
                 seed: int = 0, epoch: int = 0):
        self.split_path = Path(split_path)
        if not self.split_path.is_dir():
            raise FileNotFoundError(f"no split folder {self.split_path} (export the dataset first: dolo.dataset)")
        if not (self.split_path / "extra.jsonl").is_file():
            raise FileNotFoundError(f"split folder {self.split_path} has no extra.jsonl: not an exported split")
        self.items = labels_mod.read_split(self.split_path)
        if not self.items:
            raise ValueError(f"split {self.split_path} is empty: extra.jsonl lists no images")
        if flip_p is None:
            flip_p = 0.5 if self.split_path.name == TRAIN_SPLIT else 0.0
        if not 0.0 <= flip_p <= 1.0:
            raise ValueError(f"flip_p must be in [0, 1], got {flip_p}")
        self.input_hw = tuple(int(s) for s in input_hw)
        self.flip_p = float(flip_p)
        self.seed = int(seed)
        self.epoch = int(epoch)

    def set_epoch(self, epoch: int) -> None:
        """Choose the epoch whose flips ``__getitem__`` gives (call before iterating; workers copy the dataset)."""
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.items)

    def flipped(self, index: int) -> bool:
        """Whether item ``index`` is mirrored this epoch: a function of (seed, epoch, index) only."""
        if self.flip_p <= 0.0:
            return False
        return bool(np.random.default_rng([self.seed, self.epoch, int(index)]).random() < self.flip_p)

    def load(self, index: int, flip: bool) -> tuple[torch.Tensor, torch.Tensor]:
        """Item ``index`` with the flip given (not drawn): (image float32 (3, H, W) 0..1, rows float32 (N, 10))."""
        image_path, rows = self.items[index]
        image, rows = labels_mod.prepare(image_path, rows, self.input_hw, flip=flip)
        tensor = torch.from_numpy(np.ascontiguousarray(image.transpose(2, 0, 1))).float().div_(255.0)
        return tensor, torch.as_tensor(rows, dtype=torch.float32)

    def __getitem__(self, index: int) -> tuple[torch.Tensor, torch.Tensor]:
        return self.load(index, self.flipped(index))


def collate(batch: Sequence[tuple[torch.Tensor, torch.Tensor]]) -> tuple[torch.Tensor, torch.Tensor]:
    """[(image, rows)] -> (images (B, 3, H, W), targets (M, 11): ``dolo.train.loss.TARGET_COLUMNS``)."""
    images = torch.stack([image for image, _ in batch])
    return images, labels_to_targets([rows for _, rows in batch])


class EpochSampler(Sampler):
    """A permutation of the indices drawn from (seed, epoch): the order is reproducible per epoch number."""

    def __init__(self, length: int, seed: int = 0, shuffle: bool = True):
        self.length, self.seed, self.shuffle, self.epoch = int(length), int(seed), bool(shuffle), 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return self.length

    def __iter__(self) -> Iterator[int]:
        if not self.shuffle:
            return iter(range(self.length))
        order = np.random.default_rng([self.seed, self.epoch]).permutation(self.length)
        return iter(int(i) for i in order)


class EpochLoader(DataLoader):
    """A DataLoader whose ``set_epoch`` sets both the order and the flips."""

    def set_epoch(self, epoch: int) -> None:
        self.dataset.set_epoch(epoch)
        self.sampler.set_epoch(epoch)


def make_loader(dataset_dir: Path, split: str, batch_size: int, input_hw: tuple[int, int] = (256, 320),
                seed: int = 0, workers: int = 0, flip_p: Optional[float] = None,
                shuffle: Optional[bool] = None) -> EpochLoader:
    """A loader over ``DIR/yolo/<split>``: shuffled and flipped for train, in order and unflipped otherwise.
    Call ``loader.set_epoch(e)`` before each epoch."""
    dataset = DoloDataset(split_dir(dataset_dir, split), input_hw=input_hw, flip_p=flip_p, seed=seed)
    if shuffle is None:
        shuffle = split == TRAIN_SPLIT
    sampler = EpochSampler(len(dataset), seed=seed, shuffle=shuffle)
    return EpochLoader(dataset, batch_size=batch_size, sampler=sampler, num_workers=workers, collate_fn=collate,
                       pin_memory=False, drop_last=False)
