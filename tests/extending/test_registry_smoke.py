"""Every registered component, built-in or plugin, is built and takes one step.

A component is built from its defaults, unless it needs paths or a partner (an encoder, a
class set): then :data:`TINY` gives its tiny arguments, made from data generated in
``tmp_path``. A new component that cannot be built from defaults and is not in the table
fails here with the message to add it; nothing is skipped.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import pytest
import torch
from extending_helpers import (
    CARPARK_RUNS,
    TINY_NET,
    write_blob_photos,
    write_coco,
    write_cutouts,
    write_images,
    write_mask_folder,
)

from blindkit.batch import validate_blind_batch
from blindkit.data import BadSampleLog, ClassSet, Source
from blindkit.data.class_sets import GROUPS
from blindkit.registry import REGISTRY, Entry

COCO_NAMES = sorted(
    {n for members in GROUPS.values() for n in members}
    | {"car", "person", "fire hydrant", "cow", "fork"}
)


@dataclass
class Tiny:
    """Paths of the generated data, and a tiny encoder checkpoint."""

    tmp: Path
    carpark: Path
    ckpt: Path

    def coco(self) -> Path:
        return write_coco(self.tmp / "coco", COCO_NAMES, per_class=1, empty=6)

    def images(self) -> Path:
        return write_images(self.tmp / "images")


def _seqs(t: Tiny) -> dict[str, Any]:
    return {
        "root": str(t.carpark),
        "train": [f"{CARPARK_RUNS[0]}/centre", f"{CARPARK_RUNS[1]}/centre"],
    }


def _vq() -> Any:
    from blindkit.models import VQVAE2

    return VQVAE2(**TINY_NET)


def _blind_pairs(t: Tiny) -> Any:
    from blindkit.data import BlindDataModule, CocoInstances

    coco = t.coco()
    return BlindDataModule(
        [CocoInstances(str(coco / "annotations.json"), str(coco / "images"), min_area=16)],
        ClassSet(names=["car"]),
        image_size=32,
        batch_size=2,
        cutout_size=32,
    )


#: (kind, name) -> factory of the component from tiny data. Also the partner of each task.
TINY: dict[tuple[str, str], Callable[[Tiny], Any]] = {
    ("class_set", "classes"): lambda t: ClassSet(names=["car"], groups=["animals"]),
    ("overlay_source", "coco"): lambda t: REGISTRY.get("overlay_source", "coco")(
        str(t.coco() / "annotations.json"), str(t.tmp / "coco" / "images"), min_area=16
    ),
    ("overlay_source", "image-folder"): lambda t: REGISTRY.get("overlay_source", "image-folder")(
        str(t.images())
    ),
    ("overlay_source", "cutout-folder"): lambda t: REGISTRY.get("overlay_source", "cutout-folder")(
        str(write_cutouts(t.tmp / "cutouts", ["car"]))
    ),
    ("overlay_source", "shapes"): lambda t: REGISTRY.get("overlay_source", "shapes")(
        4, 2, 4, 2, natural=True, size=32, class_name="car"
    ),
    ("mask_provider", "mask-folder"): lambda t: REGISTRY.get("mask_provider", "mask-folder")(
        str(write_mask_folder(t.tmp / "faces", ["car"]) / "img"),
        str(t.tmp / "faces" / "mask"),
        min_area=16,
    ),
    ("mask_provider", "segmenter-masks"): lambda t: REGISTRY.get(
        "mask_provider", "segmenter-masks"
    )(
        str(write_blob_photos(t.tmp / "photos", (0.95, 0.95, 0.1))),
        __import__("blindkit_segmasks").ColourRange([0.75, 0.75, 0], [1, 1, 0.35]),
        "car",
        min_area=16,
    ),
    ("overlay_source", "procedural-occluders"): lambda t: REGISTRY.get(
        "overlay_source", "procedural-occluders"
    )(count=8, size=32, class_name="car"),
    ("datamodule", "blind-pairs"): _blind_pairs,
    ("datamodule", "synthetic-shapes"): lambda t: REGISTRY.get("datamodule", "synthetic-shapes")(
        size=32, train_length=4, val_length=2, batch_size=2
    ),
    ("datamodule", "carpark-poses"): lambda t: REGISTRY.get("datamodule", "carpark-poses")(
        **_seqs(t), val=[f"{CARPARK_RUNS[2]}/centre"], batch_size=4
    ),
    ("datamodule", "carpark-places"): lambda t: REGISTRY.get("datamodule", "carpark-places")(
        **_seqs(t),
        database=f"{CARPARK_RUNS[0]}/centre",
        queries=[f"{CARPARK_RUNS[2]}/centre"],
        pair_radius=3.0,
        batch_size=4,
    ),
    ("task", "blind"): lambda t: REGISTRY.get("task", "blind")(_vq(), grid_size=0),
    ("task", "vqvae"): lambda t: REGISTRY.get("task", "vqvae")(_vq(), grid_size=0),
    ("model", "vqvae2"): lambda t: _vq(),
    ("downstream_task", "pose-regression"): lambda t: REGISTRY.get(
        "downstream_task", "pose-regression"
    )(str(t.ckpt), image_size=32),
    ("downstream_task", "posenet"): lambda t: REGISTRY.get("downstream_task", "posenet")(
        __import__("blindkit.downstream", fromlist=["ResNetBackbone"]).ResNetBackbone(
            widths=(8, 8, 16, 16), blocks=(1, 1, 1, 1)
        ),
        hidden=16,
    ),
    ("downstream_task", "place-recognition"): lambda t: REGISTRY.get(
        "downstream_task", "place-recognition"
    )(str(t.ckpt), descriptor_dim=8, image_size=32, positive_radius=3.0),
}

#: The datamodule each task trains on for its step.
PARTNER = {
    ("task", "blind"): ("datamodule", "synthetic-shapes"),
    ("task", "vqvae"): ("datamodule", "synthetic-shapes"),
    ("downstream_task", "pose-regression"): ("datamodule", "carpark-poses"),
    ("downstream_task", "posenet"): ("datamodule", "carpark-poses"),
    ("downstream_task", "place-recognition"): ("datamodule", "carpark-places"),
}


def _build(entry: Entry, tiny: Tiny) -> Any:
    key = (entry.kind, entry.name)
    if key in TINY:
        return TINY[key](tiny)
    try:
        return entry.obj()
    except Exception as exc:
        pytest.fail(
            f"{entry.kind} {entry.name!r} ({entry.import_path}, from {entry.origin}) cannot be built "
            f"from its defaults ({type(exc).__name__}: {exc}); add its tiny arguments to TINY"
        )


def _class_set_for(src: Source) -> ClassSet:
    return ClassSet(names=["car"])


def _fit_one_step(module: pl.LightningModule, dm: pl.LightningDataModule, tmp: Path) -> None:
    before = [p.detach().clone() for p in module.parameters() if p.requires_grad]
    trainer = pl.Trainer(
        accelerator="cpu",
        devices=1,
        max_steps=1,
        limit_val_batches=1,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        num_sanity_val_steps=0,
        default_root_dir=tmp,
    )
    trainer.fit(module, dm)
    assert trainer.global_step == 1
    after = [p for p in module.parameters() if p.requires_grad]
    assert any(not torch.equal(a, b) for a, b in zip(before, after, strict=True)), (
        "no parameter moved"
    )


ENTRIES = REGISTRY.list()


def test_the_registry_holds_builtins_and_plugins() -> None:
    origins = {e.origin.split(" ")[0] for e in ENTRIES}
    assert {"blindkit", "plugin:placerec", "plugin:occluders", "plugin:segmasks"} <= origins
    kinds = {e.kind for e in ENTRIES}
    assert kinds == set(__import__("blindkit.registry", fromlist=["KINDS"]).KINDS)


@pytest.mark.parametrize("entry", ENTRIES, ids=lambda e: f"{e.kind}:{e.name}")
def test_component_builds_and_steps(
    entry: Entry, tmp_path: Path, carpark_root: Path, encoder_ckpt: Path
) -> None:
    tiny = Tiny(tmp_path, carpark_root, encoder_ckpt)
    obj = _build(entry, tiny)
    assert isinstance(obj, entry.obj)
    if entry.kind == "model":
        x = torch.rand(2, 3, 32, 32)
        out = obj(x)
        recon = out[0] if isinstance(out, tuple) else out
        assert recon.shape == x.shape and bool(torch.isfinite(recon).all())
    elif entry.kind == "class_set":
        assert isinstance(obj, ClassSet)
        found = obj.resolve(dict(enumerate([*COCO_NAMES, "occluder"])), strict=False)
        assert found and all(obj.matches(n) for n in found.values())
    elif entry.kind in ("overlay_source", "mask_provider"):
        assert isinstance(obj, Source)
        index = obj.scan(_class_set_for(obj), BadSampleLog())
        assert index.backgrounds or index.objects
        if index.objects:
            rgb, mask = obj.load_objects(index.objects[0].image, index.objects[:1])[0]
            assert rgb.shape[0] == 3 and mask.shape[1:] == rgb.shape[1:] and float(mask.sum()) > 0
        else:
            assert obj.load_image(index.backgrounds[0]).shape[0] == 3
        if entry.kind == "mask_provider":
            image, mask = obj.load_natural(index.naturals[0])
            assert mask.shape[1:] == image.shape[1:] and float(mask.sum()) > 0
    elif entry.kind == "datamodule":
        obj.setup("fit")
        batch = next(iter(obj.train_dataloader()))
        batch = obj.on_after_batch_transfer(batch, 0)
        assert isinstance(batch, dict) and all(isinstance(v, torch.Tensor) for v in batch.values())
        if "overlay" in batch:
            validate_blind_batch(batch)
    elif entry.kind in ("task", "downstream_task"):
        partner = PARTNER.get((entry.kind, entry.name))
        if partner is None:
            pytest.fail(f"{entry.kind} {entry.name!r}: name the datamodule it trains on in PARTNER")
        _fit_one_step(obj, TINY[partner](tiny), tmp_path)
    else:  # a new kind must get its own step here
        pytest.fail(f"no smoke step for kind {entry.kind!r}")
