"""Every shipped recipe (and every plugin's) is validated and run for two steps on tiny data.

Each recipe is loaded as the CLI loads it (``compose`` and short names resolved), then made
tiny by rules keyed on the classes it names: networks shrink, images are 32 px, every data
path is pointed at data generated in ``tmp_path`` for exactly the classes the recipe names
(COCO JSON + PNGs, mask folders, cut-outs, images with coloured blobs, a car-park render),
encoder checkpoints become a tiny one. A fragment (``model/``, ``data/``, ``trainer/``) gets
tiny partners for the sections it lacks. A recipe naming a class no rule knows fails, naming
it: nothing is skipped.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import pytest
import yaml
from extending_helpers import (
    CARPARK_RUNS,
    PLUGINS,
    TINY_NET,
    write_blob_photos,
    write_coco,
    write_cutouts,
    write_images,
    write_mask_folder,
)

from blindkit.recipe import _import, list_recipes, load_recipe
from blindkit.recipe_check import check_recipe
from blindkit.registry import REGISTRY

SHIPPED = list_recipes()
PLUGIN_RECIPES = sorted(p for plugin in PLUGINS for p in (plugin / "recipes").glob("*.yaml"))
ALL = [*SHIPPED, *(str(p) for p in PLUGIN_RECIPES)]


def _cls(node: dict[str, Any]) -> type:
    return _import(REGISTRY.resolve_class_path(str(node["class_path"])))  # type: ignore[no-any-return]


def _sub(node: Any, dotted: str) -> bool:
    """Whether a class node's class is (a subclass of) ``dotted``."""
    if not isinstance(node, dict) or "class_path" not in node:
        return False
    return issubclass(_cls(node), _import(dotted))


class Tinifier:
    """Rewrite a config in place so that it runs in seconds on generated data."""

    def __init__(self, tmp: Path, carpark: Path, ckpt: Path) -> None:
        self.tmp, self.carpark, self.ckpt = tmp, carpark, ckpt
        self.n = 0

    def folder(self, name: str) -> Path:
        self.n += 1
        return self.tmp / f"{self.n:02d}_{name}"

    # ------------------------------------------------------------- data
    def class_names(self, node: dict[str, Any]) -> list[str]:
        cs = _cls(node)(**(node.get("init_args") or {}))
        if not cs.names:
            pytest.fail(f"class set {cs!r} names no class by name; add a tiny-data rule for ids")
        return list(cs.names)

    def source(self, src: dict[str, Any], names: list[str]) -> None:
        a = src.setdefault("init_args", {})
        if _sub(src, "blindkit.data.coco.CocoInstances"):
            root = write_coco(self.folder("coco"), names, per_class=4, empty=8)
            a.update(
                annotation_file=str(root / "annotations.json"),
                image_dir=str(root / "images"),
                min_area=16,
            )
        elif _sub(src, "blindkit.data.folders.MaskFolder"):
            root = write_mask_folder(self.folder("masks"), names)
            a.update(image_dir=str(root / "img"), mask_dir=str(root / "mask"), min_area=16)
        elif _sub(src, "blindkit.data.folders.CutoutFolder"):
            a.update(root=str(write_cutouts(self.folder("cutouts"), names)))
        elif _sub(src, "blindkit.data.folders.ImageFolder"):
            a.update(root=str(write_images(self.folder("images"))))
        elif _sub(src, "blindkit_segmasks.SegmenterMasks"):
            seg = a.get("segmenter")
            if not _sub(seg, "blindkit_segmasks.ColourRange"):
                pytest.fail(f"no tiny photos for segmenter {seg!r}; add a rule")
            lo, hi = seg["init_args"]["lower"], seg["init_args"]["upper"]
            colour = [(x + y) / 2 for x, y in zip(lo, hi, strict=True)]
            a.update(
                image_dir=str(write_blob_photos(self.folder("photos"), colour)),
                min_area=16,
                cache_dir=str(self.folder("mask_cache")),
            )
        elif _sub(src, "blindkit_occluders.ProceduralOccluders"):
            a.update(count=16, size=32)
        else:
            pytest.fail(
                f"no tiny-data rule for source {src['class_path']}; add one to Tinifier.source"
            )

    def sequences(self, seqs: Any) -> Any:
        if seqs is None:
            return None
        one = isinstance(seqs, str)
        out = []
        for s in [seqs] if one else seqs:
            run = str(s).split("/")[0]
            if run not in CARPARK_RUNS:
                pytest.fail(f"sequence {s!r}: the tiny car park renders only {CARPARK_RUNS}")
            out.append(f"{run}/centre")
        return out[0] if one else out

    def data(self, node: dict[str, Any]) -> None:
        a = node.setdefault("init_args", {})
        if _sub(node, "blindkit.data.synthetic.SyntheticShapesDataModule"):  # a preset: first
            a.update(size=32, train_length=8, val_length=4, batch_size=4, num_workers=0)
        elif _sub(node, "blindkit.data.datamodule.BlindDataModule"):
            names = self.class_names(a["class_set"])
            for src in a["sources"]:
                self.source(src, names)
            a.update(
                image_size=32,
                batch_size=2,
                cutout_size=32,
                num_workers=0,
                persistent_workers=False,
                val_size=2,
                max_cutouts=32,
                progress=False,
            )
        elif _sub(node, "blindkit.downstream.data.PoseDataModule") or _sub(
            node, "blindkit_placerec.PlaceDataModule"
        ):
            a["root"] = str(self.carpark)
            for key in ("train", "val", "test", "database", "queries"):
                if key in a:
                    a[key] = self.sequences(a[key])
            for key in ("train_floors", "eval_floors", "floors"):
                if a.get(key) is not None:
                    a[key] = [0]
            a.update(batch_size=4, num_workers=0)
            if "pair_radius" in a or _sub(node, "blindkit_placerec.PlaceDataModule"):
                a["pair_radius"] = 3.0
        else:
            pytest.fail(
                f"no tiny-data rule for datamodule {node['class_path']}; add one to Tinifier.data"
            )

    # ------------------------------------------------------------- model
    def nets(self, node: Any) -> None:
        """Shrink every network found under ``node``."""
        if isinstance(node, dict):
            if _sub(node, "blindkit.models.vqvae2.VQVAE2"):
                node["init_args"] = dict(TINY_NET)
            elif _sub(node, "blindkit.downstream.heads.ResNetBackbone"):
                node["init_args"] = {"widths": [8, 8, 16, 16], "blocks": [1, 1, 1, 1]}
            for v in node.values():
                self.nets(v)
        elif isinstance(node, list):
            for v in node:
                self.nets(v)

    def model(self, node: dict[str, Any]) -> None:
        self.nets(node)
        a = node.setdefault("init_args", {})
        if isinstance(a.get("encoder"), str):
            a["encoder"] = str(self.ckpt)
        if _sub(node, "blindkit.downstream.base.DownstreamTask"):
            a["image_size"] = 32 if "image_size" in _params(node) else a.get("image_size")
            a = {k: v for k, v in a.items() if v is not None}
            node["init_args"] = a
        if _sub(node, "blindkit.downstream.pose_tasks.PoseNetTask"):
            a["hidden"] = 16
        if _sub(node, "blindkit_placerec.PlaceRecognitionTask"):
            a.update(descriptor_dim=16, positive_radius=3.0)

    def trainer(self, node: dict[str, Any]) -> None:
        for key in ("val_check_interval", "strategy", "num_nodes", "max_time", "sync_batchnorm"):
            node.pop(key, None)
        if str(node.get("precision", "")).startswith("16"):
            node["precision"] = "bf16-mixed"  # the recipe's GPU precision, as a CPU can run it
        node.update(
            accelerator="cpu",
            devices=1,
            max_steps=2,
            limit_val_batches=1,
            num_sanity_val_steps=0,
            logger=False,
            enable_progress_bar=False,
            enable_model_summary=False,
            default_root_dir=str(self.tmp / "root"),
            log_every_n_steps=1,
        )
        if "callbacks" not in node:
            node["enable_checkpointing"] = False


def _params(node: dict[str, Any]) -> set[str]:
    import inspect

    return set(inspect.signature(_cls(node)).parameters)


def _complete(config: dict[str, Any]) -> dict[str, Any]:
    """Give a fragment the sections it lacks: a tiny blind model, generated shapes, a trainer."""
    tiny = load_recipe("experiments/tiny_blind")
    out = copy.deepcopy(config)
    data = out.get("data")
    if "model" not in out:
        if _sub(data, "blindkit.downstream.data.PoseDataModule"):
            out["model"] = {"class_path": "pose-regression", "init_args": {"encoder": "ckpt"}}
        elif _sub(data, "blindkit_placerec.PlaceDataModule"):
            out["model"] = {"class_path": "place-recognition", "init_args": {"encoder": "ckpt"}}
        else:
            out["model"] = copy.deepcopy(tiny["model"])
    if "data" not in out:
        if _sub(out["model"], "blindkit.downstream.base.DownstreamTask"):
            pytest.fail("a downstream model fragment needs a data partner rule")
        out["data"] = copy.deepcopy(tiny["data"])
    out.setdefault("trainer", {})
    return out


def test_recipes_are_shipped_and_versioned() -> None:
    names = set(SHIPPED)
    wanted = {
        "quickstart",
        "experiments/coco_person_blind",
        "experiments/coco_car_blind",
        "experiments/coco_vehicles_blind",
        "experiments/face_glasses_blind",
        "experiments/face_hats_blind",
        "experiments/carpark_pretrain_blind",
        "experiments/carpark_pretrain_nonblind",
        "experiments/carpark_pose",
        "experiments/carpark_posenet",
        "experiments/coco_person_nonblind",
    }
    assert wanted <= names, wanted - names
    assert {n.split("/")[0] for n in names} >= {"model", "data", "trainer", "experiments"}
    root = Path(__file__).resolve().parents[2] / "recipes"
    for path in [*root.rglob("*.yaml"), *PLUGIN_RECIPES]:
        assert yaml.safe_load(path.read_text()).get("blindkit_recipe") == 1, path


@pytest.mark.parametrize("name", ALL, ids=lambda n: Path(n).stem if n.endswith(".yaml") else n)
def test_recipe_validates_and_runs_two_steps(
    name: str,
    tmp_path: Path,
    carpark_root: Path,
    encoder_ckpt: Path,
) -> None:
    from blindkit import engine

    config = _complete(load_recipe(name))
    tiny = Tinifier(tmp_path, carpark_root, encoder_ckpt)
    tiny.data(config["data"])
    tiny.model(config["model"])
    tiny.trainer(config["trainer"])
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump({"blindkit_recipe": 1, **config}, sort_keys=False))
    check_recipe([path])  # what `blindkit recipe validate` runs: types, paths, class names
    built = engine.build([path], save_config=False)  # what `blindkit fit` builds
    built.trainer.fit(built.model, built.datamodule)
    assert built.trainer.global_step == 2


def test_a_downstream_head_is_scored_with_blindkit_test(
    tmp_path: Path,
    carpark_root: Path,
    encoder_ckpt: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """docs/downstream.md: fit a pose head, then `blindkit test --ckpt_path …/last.ckpt`."""
    from blindkit.cli import main

    config = _complete(load_recipe("experiments/carpark_pose"))
    tiny = Tinifier(tmp_path, carpark_root, encoder_ckpt)
    tiny.data(config["data"])
    tiny.model(config["model"])
    tiny.trainer(config["trainer"])
    config["trainer"].pop("enable_checkpointing", None)  # this run keeps its checkpoint
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump({"blindkit_recipe": 1, **config}, sort_keys=False))
    monkeypatch.chdir(tmp_path)
    root = tmp_path / "run"
    assert main(["fit", "--config", str(path), "--trainer.default_root_dir", str(root)]) == 0
    (last,) = root.rglob("last.ckpt")
    capsys.readouterr()
    assert main(["test", "--config", str(path), "--ckpt_path", str(last)]) == 0
    out = capsys.readouterr().out
    assert "test/median_t" in out or "test/loss" in out, out
