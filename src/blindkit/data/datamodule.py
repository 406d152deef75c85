"""``BlindDataModule``: Siamese pairs (x_c, x_c', M) made afresh at every step (§III-B).

The DataLoader only reads and resizes backgrounds (Z_c) and natural images (Z_c'). When a batch
reaches the device, ``on_after_batch_transfer`` augments it with kornia and pastes cut-outs
from the bank with :class:`~blindkit.data.overlay.Overlay` (torchgeo style), so every batch
that reaches the task follows :class:`~blindkit.batch.BlindBatch`.

Every random choice of a pair is a function of ``(seed, epoch, index)``
(:mod:`blindkit.data.seeding`): validation shows the same pairs every epoch, the overlays do
not depend on the number of processes, and a run resumed mid-epoch
(:meth:`BlindDataModule.state_dict`) trains on the pairs the uninterrupted run would have.

Setup reads annotations and file listings only: images are verified when first read
(:mod:`blindkit.data.lazy`), and the cut-out banks are built on first use; ``verify_images``
restores the check of every image (and the banks) at setup.
"""

from __future__ import annotations

import warnings
from typing import Any, Literal, cast

import lightning.pytorch as pl
import torch
from torch import Tensor
from torch.utils.data import DataLoader

from blindkit.batch import BlindBatch
from blindkit.data.augment import TrainAugmentation
from blindkit.data.class_sets import ClassSet
from blindkit.data.cutouts import CutoutBank, LazyBanks, progress_bar
from blindkit.data.datasets import BackgroundDataset, NaturalCollate, NaturalDataset, ResizeMode
from blindkit.data.errors import ClassSetError, DataError, EmptySplitError
from blindkit.data.lazy import BAD_SAMPLES, CheckedDataset, ReportingCollate
from blindkit.data.overlay import Overlay, OverlayOutput
from blindkit.data.seeding import EpochSampler, per_sample_params, sample_seed, torch_rng_seeded
from blindkit.data.source import (
    BadSampleLog,
    HeldOutSplit,
    ImageRef,
    ObjectRef,
    OnBadSample,
    Source,
)
from blindkit.data.splits import (
    Pair,
    Split,
    check_unique_names,
    count_per_source,
    describe_splits,
)
from blindkit.registry import register

__all__ = ["BlindDataModule", "Split"]


@register("datamodule", "blind-pairs")
class BlindDataModule(pl.LightningDataModule):
    """Blinding data from overlay sources, mask providers and a class set.

    Args:
        sources: where backgrounds, natural images and cut-outs come from
            (``coco``, ``mask-folder``, ``cutout-folder``, ``image-folder``...).
        class_set: the classes to blind (``car``, ``vehicles``, ``classes`` with names...).
        overlay: the compositing module; ``None`` uses :class:`Overlay` defaults.
        image_size: output side, or ``(H, W)``; divisible by 8 (VQ-VAE-2 downsamples by 8).
        resize: ``resize`` stretches images to the size; ``letterbox`` keeps their aspect
            ratio and pads with ``pad_value``. Masks are resized nearest-neighbour.
        pad_value: grey level of letterbox padding.
        cutout_size: canvas side of the cut-out bank.
        max_cutouts: at most this many cut-outs (a seeded random subset) per split.
        background_sources: names of the sources whose Z_c serve as backgrounds; ``None``
            uses every source's. Source names must be unique (see each source's ``name``).
        max_class_images: at most this many training images that hold the class (a seeded
            subset, by image): only their natural images and cut-outs reach training. ``None``
            keeps all; the held-out split is never subsetted. The data-size axis of a
            learning curve.
        batch_size: backgrounds per batch.
        shuffle: shuffle the training backgrounds (an order seeded by ``(seed, epoch)``).
        num_workers: DataLoader workers.
        pin_memory: pin host memory for faster transfer to a GPU.
        persistent_workers: keep workers alive between epochs (needs ``num_workers > 0``).
        natural_ratio: natural images (Z_c' with class masks, for L_r) per background.
        held_out: the held-out split (default: 10 % of images by hash of their file name);
            evaluation overlay sets and validation come only from it.
        exclude_held_out: keep held-out images out of training.
        augment: apply ``augmentation`` to training batches.
        augmentation: train-time kornia augmentation; ``None`` uses the defaults.
        mask_mode: ``binary`` puts the binary M in ``overlay_mask``; ``soft`` the
            compositing weight (feathered edges). The one place the mask mode is chosen:
            the task uses ``overlay_mask`` as it comes.
        on_bad_sample: ``raise`` at the first bad file, annotation or mask; ``skip`` it and
            count: the skips of setup in one warning at its end, images found bad when first
            read (see ``verify_images``) in one warning per batch that meets new ones.
        verify_images: decode every image and build the cut-out banks during setup, so a
            corrupt file fails there (or is skipped), never mid-epoch. Off (the default),
            setup reads no image: each is verified when first read and a bad one follows
            ``on_bad_sample`` then (raised, or skipped and replaced by the next good one).
        val_size: at most this many held-out backgrounds in validation.
        seed: seed of the cut-out subset, the training order and every overlay, natural-image
            and augmentation draw.
        progress: show progress bars during setup.
    """

    def __init__(
        self,
        sources: list[Source],
        class_set: ClassSet,
        overlay: Overlay | None = None,
        image_size: int | tuple[int, int] = 128,
        resize: ResizeMode = "letterbox",
        pad_value: float = 0.5,
        cutout_size: int = 64,
        max_cutouts: int | None = 4096,
        background_sources: list[str] | None = None,
        max_class_images: int | None = None,
        batch_size: int = 16,
        shuffle: bool = True,
        num_workers: int = 0,
        pin_memory: bool = False,
        persistent_workers: bool = False,
        natural_ratio: float = 0.0,
        held_out: HeldOutSplit | None = None,
        exclude_held_out: bool = True,
        augment: bool = True,
        augmentation: TrainAugmentation | None = None,
        mask_mode: Literal["binary", "soft"] = "binary",
        on_bad_sample: OnBadSample = "raise",
        verify_images: bool = False,
        val_size: int | None = 256,
        seed: int = 0,
        progress: bool = False,
    ) -> None:
        super().__init__()
        size = (image_size, image_size) if isinstance(image_size, int) else tuple(image_size)
        if len(size) != 2 or size[0] % 8 or size[1] % 8 or min(size) <= 0:
            raise ValueError(f"image_size must be positive and divisible by 8, got {image_size}")
        if not sources:
            raise ValueError("BlindDataModule needs at least one source")
        if natural_ratio < 0 or batch_size < 1:
            raise ValueError("natural_ratio must be >= 0 and batch_size >= 1")
        if max_class_images is not None and max_class_images < 1:
            raise ValueError(f"max_class_images must be >= 1 or None, got {max_class_images}")
        check_unique_names(sources)
        self.sources, self.class_set = list(sources), class_set
        self.overlay = overlay if overlay is not None else Overlay()
        self.size: tuple[int, int] = (int(size[0]), int(size[1]))
        self.resize, self.pad_value = resize, pad_value
        self.cutout_size, self.max_cutouts = cutout_size, max_cutouts
        self.background_sources = background_sources
        self.max_class_images = max_class_images
        self.batch_size, self.num_workers, self.shuffle = batch_size, num_workers, shuffle
        self.pin_memory = pin_memory
        self.persistent_workers = persistent_workers and num_workers > 0
        self.natural_ratio = natural_ratio
        self.held_out = held_out if held_out is not None else HeldOutSplit()
        self.exclude_held_out = exclude_held_out
        self.augmentation = (augmentation or TrainAugmentation()) if augment else None
        self.mask_mode, self.on_bad_sample = mask_mode, on_bad_sample
        self.verify_images, self.val_size = verify_images, val_size
        self.seed, self.progress = seed, progress
        self.train_split, self.val_split = Split(), Split()
        self.per_source: dict[str, dict[str, int]] = {}  # set by scan()
        self.banks: dict[str, CutoutBank] = LazyBanks(self._build_bank)
        self._checked: dict[str, CheckedDataset] = {}
        self._train_objects: list[tuple[Source, ObjectRef]] = []
        self._reported: set[tuple[str, int]] = set()
        self._device_banks: dict[tuple[str, str], CutoutBank] = {}
        self.bad = BadSampleLog(on_bad_sample)
        self._ready = False
        self._resume: dict[str, int] | None = None

    # ------------------------------------------------------------------ setup
    def scan(self) -> None:
        """Scan the sources and split them into train / held-out (no image decoding)."""
        names = {s.name for s in self.sources}
        for wanted in self.background_sources or ():
            if wanted not in names:
                raise DataError(
                    f"background_sources names {wanted!r}; the sources are {', '.join(sorted(names))}"
                )
        self.train_split, self.val_split = Split(), Split()
        n_objects = 0
        found: list[str] = []
        known: dict[str, list[str]] = {}
        for src in self.sources:
            index = src.scan(self.class_set, self.bad)
            n_objects += len(index.objects)
            found += index.classes
            if index.categories:
                known[src.name] = index.categories
            use_bg = self.background_sources is None or src.name in self.background_sources
            for ref in index.backgrounds if use_bg else []:
                self._split_for(ref).backgrounds.append((src, ref))
            for ref in index.naturals:
                self._split_for(ref).naturals.append((src, ref))
            for obj in index.objects:
                self._split_for(obj.image).objects.append((src, obj))
        if self.max_class_images is not None:
            seed = sample_seed(self.seed, "class-images", "train") % 2**31
            self.train_split.keep_class_images(self.max_class_images, seed)
        self.per_source = count_per_source(self.train_split, self.val_split)
        missing = self.class_set.missing(found)
        if missing:
            listing = "; ".join(f"{k}: {', '.join(v)}" for k, v in known.items()) or "(none)"
            raise ClassSetError(
                f"class set {self.class_set.name!r}: {', '.join(map(repr, missing))} is in none "
                f"of the sources; their classes are {listing}"
            )
        if n_objects == 0:
            raise EmptySplitError(
                f"class set {self.class_set.name!r} matches no usable object in "
                f"{', '.join(s.name for s in self.sources)} (check the class names, min_area, "
                "min_visibility)"
            )

    def _split_for(self, ref: ImageRef) -> Split:
        if self.held_out(ref.key):
            return self.val_split
        return self.train_split

    def verify(self, items: list[Pair], natural: bool, what: str) -> list[Pair]:
        """The items that load (each decoded once); the others are reported."""
        kept, bar = [], progress_bar(len(items), f"verify {what}", self.progress)
        for src, ref in items:
            try:
                src.load_natural(ref) if natural else src.load_image(ref)
                kept.append((src, ref))
            except DataError as exc:
                self.bad.report(exc)
            if bar is not None:
                bar.update(1)
        if bar is not None:
            bar.close()
        return kept

    def setup(self, stage: str | None = None) -> None:
        """Scan, split and build the datasets (once); see ``verify_images`` for the images."""
        if self._ready:
            return
        self.scan()
        tr, va = self.train_split, self.val_split
        train_bg = tr.backgrounds + ([] if self.exclude_held_out else va.backgrounds)
        train_nat = tr.naturals + ([] if self.exclude_held_out else va.naturals)
        self._train_objects = tr.objects + ([] if self.exclude_held_out else va.objects)
        val_bg = va.backgrounds[: self.val_size] if self.val_size is not None else va.backgrounds
        val_nat = va.naturals if self.natural_ratio > 0 else []
        if self.verify_images:
            train_bg = self.verify(train_bg, False, "backgrounds")
            val_bg = self.verify(val_bg, False, "held-out backgrounds")
            if self.natural_ratio > 0:
                train_nat = self.verify(train_nat, True, "natural images")
                val_nat = self.verify(val_nat, True, "held-out natural images")
        if not train_bg:
            raise EmptySplitError(
                f"no training backgrounds: every image of the sources contains {self.class_set.name!r} "
                "or is held out; add an image-folder source or lower held_out.fraction"
            )
        if not va.objects and val_bg:
            warnings.warn(
                "the held-out split has no cut-outs; validation pastes training cut-outs",
                stacklevel=2,
            )
        self.banks = LazyBanks(self._build_bank)
        if self.verify_images:
            _ = self.banks["train"], self.banks["val"]  # built now, as checked
        self.train_set = self._checked_set("train", BackgroundDataset(train_bg, *self._fit))
        self.val_set = self._checked_set("val", BackgroundDataset(val_bg, *self._fit))
        self.train_naturals = self._naturals("train-natural", train_nat)
        self.val_naturals = self._naturals("val-natural", val_nat)
        if self.natural_ratio > 0 and self.train_naturals is None:
            warnings.warn("natural_ratio > 0 but the sources have no natural images", stacklevel=2)
        self.bad.warn(f"BlindDataModule.setup ({self.class_set.name})")
        self._ready = True

    @property
    def _fit(self) -> tuple[tuple[int, int], ResizeMode, float]:
        return self.size, self.resize, self.pad_value

    def _checked_set(self, name: str, ds: Any) -> CheckedDataset:
        self._checked[name] = CheckedDataset(ds, self.bad.policy, name)
        return self._checked[name]

    def _build_bank(self, split: str) -> CutoutBank:
        """The ``train`` or ``val`` bank (a seeded subset of at most ``max_cutouts``)."""
        if split == "val" and not self.val_split.objects:
            return self.banks["train"]
        if split not in ("train", "val"):
            raise KeyError(split)
        objects = self._train_objects if split == "train" else self.val_split.objects
        seed = self.seed if split == "train" else self.seed + 1
        start = len(self.bad.skipped)
        bank = CutoutBank.build(
            objects, self.cutout_size, self.bad, self.max_cutouts, seed, self.progress
        )
        if self._ready:
            self._warn_new(self.bad.skipped[start:], f"building the {split} cut-out bank")
        return bank

    def _naturals(self, name: str, items: list[Pair]) -> NaturalDataset | None:
        if not items:
            return None
        ds = NaturalDataset(items, *self._fit)
        return cast(NaturalDataset, self._checked_set(name, ds))  # same item contract

    def _warn_new(self, messages: list[str], context: str) -> None:
        if messages:
            log = BadSampleLog("skip")
            log.skipped = list(messages)
            log.warn(f"BlindDataModule ({self.class_set.name}, {context})")

    def _note_bad(self, reports: list[tuple[str, int, str]] | None) -> None:
        """Count images found bad when first read (once each) and warn about new ones."""
        reports = list(reports or []) + [r for ds in self._checked.values() for r in ds.drain()]
        new = []
        for name, i, message in reports:
            ds = self._checked.get(name)
            if ds is not None:
                ds.bad.add(int(i))  # workers started later skip it without reading it
            if (name, int(i)) not in self._reported:
                self._reported.add((name, int(i)))
                new.append(message)
        self.bad.skipped += new
        self._warn_new(new, "reading images")

    # ------------------------------------------------------------------ loaders
    def _epoch(self) -> int:
        return self.trainer.current_epoch if self.trainer is not None else 0

    def _loader(self, ds: CheckedDataset, train: bool) -> DataLoader[Any]:
        naturals = self.train_naturals if train else self.val_naturals
        sampler = EpochSampler(len(ds), self.seed, self.shuffle, self._epoch) if train else None
        if sampler is not None and self._resume is not None:
            world = self.trainer.world_size if self.trainer is not None else 1
            sampler.skip = self._resume["batches"] * self.batch_size * world
            self._resume = None
        return DataLoader(
            ds,
            batch_size=self.batch_size,
            sampler=sampler,
            generator=torch.Generator().manual_seed(self.seed),  # not torch's global RNG
            drop_last=train and len(ds) > self.batch_size,
            num_workers=self.num_workers,
            pin_memory=self.pin_memory,
            persistent_workers=self.persistent_workers,
            collate_fn=ReportingCollate(
                NaturalCollate(naturals, self.natural_ratio, self._seed("natural", train)),
                {
                    k: v
                    for k, v in self._checked.items()
                    if k.startswith("train" if train else "val")
                },
            ),
        )

    def train_dataloader(self) -> DataLoader[Any]:
        return self._loader(self.train_set, train=True)

    def state_dict(self) -> dict[str, int]:
        """Where the training epoch stands, so a resumed run skips the batches already seen."""
        if self.trainer is None:
            return {}
        progress = self.trainer.fit_loop.epoch_loop.batch_progress.current
        return {"epoch": self.trainer.current_epoch, "batches": progress.completed}

    def load_state_dict(self, state_dict: dict[str, int]) -> None:
        """Restore the position saved by :meth:`state_dict` (the next training loader skips)."""
        self._resume = dict(state_dict) if state_dict else None

    def val_dataloader(self) -> Any:
        if len(self.val_set) == 0:
            return []
        return self._loader(self.val_set, train=False)

    def test_dataloader(self) -> Any:
        return self.val_dataloader()

    # ------------------------------------------------------------------ on the device
    def _seed(self, what: str, train: bool) -> int:
        """The seed of one kind of draw (overlay, natural, augment) of one split."""
        return sample_seed(self.seed, what, "train" if train else "val") % 2**31

    def bank(self, split: str, device: torch.device) -> CutoutBank:
        """The ``train``/``val`` cut-out bank on ``device`` (moved once, then cached)."""
        key = (split, str(device))
        if key not in self._device_banks:
            self._device_banks[key] = self.banks[split].to(device)
        return self._device_banks[key]

    def compose(
        self, batch: dict[str, Any], train: bool, generator: torch.Generator | None = None
    ) -> tuple[BlindBatch, OverlayOutput]:
        """Augment (when ``train``) and overlay a batch of backgrounds on its device.

        Args:
            batch: ``{"image", "index"?, "natural"?, "natural_mask"?}`` as the loaders yield.
            train: training (the train bank, augmentation) or evaluation (the held-out bank,
                no augmentation). The draws follow the samples' ``index`` (see
                :mod:`blindkit.data.seeding`); without one, training draws from the overlay's
                generator (or torch's RNG), evaluation from a fixed seed.
            generator: draw the whole batch's overlay from this generator instead of each
                sample's from its own seed.

        Returns:
            The :class:`BlindBatch` and the overlay's full output (boxes, parameters).
        """
        self._note_bad(batch.pop(BAD_SAMPLES, None))
        index: Tensor | None = batch.pop("index", None)
        image: Tensor = batch["image"]
        first = int(index.reshape(-1)[0]) if index is not None and index.numel() else None
        if train and self.augmentation is not None:
            aug = None if first is None else sample_seed(self._seed("augment", True), first)
            with torch_rng_seeded(aug, image.device):  # kornia draws from torch's RNG
                image, _ = self.augmentation(image)
                if "natural" in batch:
                    batch["natural"], batch["natural_mask"] = self.augmentation(
                        batch["natural"], batch["natural_mask"]
                    )
        bank = self.bank("train" if train else "val", image.device)
        params = None
        if generator is None and index is not None:
            seed = self._seed("overlay", train)
            size = (int(image.shape[-2]), int(image.shape[-1]))
            params = per_sample_params(self.overlay, index.tolist(), seed, len(bank), size)
        elif generator is None and not train:
            generator = torch.Generator().manual_seed(self.seed * 7919)
        out = self.overlay(image, bank.rgb, bank.mask, generator=generator, params=params)
        batch["image"], batch["overlay"] = image, out.overlay
        batch["overlay_mask"] = out.mask if self.mask_mode == "binary" else out.soft_mask
        batch["boxes"] = out.boxes
        return batch, out  # type: ignore[return-value]

    def on_after_batch_transfer(self, batch: Any, dataloader_idx: int) -> Any:
        if not isinstance(batch, dict) or "image" not in batch or "overlay" in batch:
            return batch
        trainer = self.trainer
        train = trainer is None or bool(trainer.training)
        return self.compose(batch, train)[0]

    def describe(self) -> str:
        """One paragraph on the splits, for logs and the preview command."""
        return describe_splits(
            self.class_set.name,
            self.train_split,
            self.val_split,
            [src.name for src in self.sources],
            self.per_source,
            self.background_sources,
        )
