from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from blindkit.data.overlay_set import OverlaySet, OverlaySetError, write_overlay_set


def _samples(n: int = 4, size: int = 16) -> list[dict]:
    g = torch.Generator().manual_seed(0)
    out = []
    for i in range(n):
        x = torch.rand(3, size, size, generator=g)
        m = torch.zeros(1, size, size)
        m[:, i : i + 5, 2:9] = 1.0
        o = torch.rand(3, size, size, generator=g)
        out.append(
            {
                "image": x,
                "overlay": x * (1 - m) + o * m,
                "overlay_mask": m,
                "class_name": "car" if i % 2 == 0 else "person",
                "record": {"image_id": 100 + i, "objects": [i], "angle": 1.5 * i},
            }
        )
    return out


def test_round_trip(tmp_path: Path) -> None:
    samples = _samples()
    root = write_overlay_set(tmp_path / "set", samples, {"source": "test", "seed": 3})
    assert root == tmp_path / "set"
    manifest = json.loads((root / "manifest.json").read_text())
    assert manifest["blindkit_overlay_set"] == 1
    assert manifest["classes"] == ["car", "person"]
    assert manifest["size"] == [16, 16]
    assert manifest["seed"] == 3
    assert manifest["samples"][1]["record"]["image_id"] == 101
    assert manifest["samples"][0]["clean"] == "clean/000000.png"
    mask_png = cv2.imread(str(root / "mask/000002.png"), cv2.IMREAD_UNCHANGED)
    assert mask_png.dtype == np.uint8 and set(np.unique(mask_png)) == {0, 255}

    ds = OverlaySet(root)
    assert len(ds) == 4 and ds.classes == ["car", "person"]
    item = ds[2]
    assert item["id"] == "000002" and item["class_name"] == "car"
    assert torch.equal(item["overlay_mask"], samples[2]["overlay_mask"])
    assert (item["image"] - samples[2]["image"]).abs().max() <= 0.5 / 255 + 1e-6
    assert (item["overlay"] - samples[2]["overlay"]).abs().max() <= 0.5 / 255 + 1e-6
    assert ds.record(1)["objects"] == [1]
    # a manifest path is accepted too, and the class filter keeps only that class
    cars = OverlaySet(root / "manifest.json", class_name="car")
    assert len(cars) == 2 and cars.classes == ["car"]
    assert {cars[i]["class_name"] for i in range(2)} == {"car"}
    batch = torch.utils.data.default_collate([ds[0], ds[1]])
    assert batch["overlay"].shape == (2, 3, 16, 16) and batch["id"] == ["000000", "000001"]


def test_written_once(tmp_path: Path) -> None:
    write_overlay_set(tmp_path, _samples(1), {})
    with pytest.raises(OverlaySetError, match=r"manifest\.json already exists"):
        write_overlay_set(tmp_path, _samples(1), {})
    write_overlay_set(tmp_path, _samples(2), {}, overwrite=True)
    assert len(OverlaySet(tmp_path)) == 2


def _tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in root.rglob("*") if p.is_file()}


def test_an_interrupted_overwrite_leaves_the_old_set_intact(tmp_path: Path) -> None:
    root = write_overlay_set(tmp_path / "set", _samples(3), {"seed": 1})
    before = _tree(root)

    def interrupted():
        yield from _samples(2)
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_overlay_set(root, interrupted(), {}, overwrite=True)
    assert _tree(root) == before and len(OverlaySet(root)) == 3
    bad = _samples(2)
    bad[1]["class_name"] = ""
    with pytest.raises(OverlaySetError, match="sample 1"):
        write_overlay_set(root, bad, {}, overwrite=True)
    assert _tree(root) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["set"]  # no temporary folder left


def test_an_overwrite_replaces_the_whole_set_and_keeps_other_files(tmp_path: Path) -> None:
    root = write_overlay_set(tmp_path, _samples(4), {})
    (tmp_path / "notes.txt").write_text("mine")
    write_overlay_set(tmp_path, _samples(1), {}, overwrite=True)
    assert len(OverlaySet(root)) == 1
    assert sorted(p.name for p in (root / "clean").iterdir()) == ["000000.png"]  # no stale PNGs
    assert (tmp_path / "notes.txt").read_text() == "mine"
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "clean",
        "manifest.json",
        "mask",
        "notes.txt",
        "overlay",
    ]


def test_set_folders_without_a_manifest_are_not_replaced(tmp_path: Path) -> None:
    (tmp_path / "clean").mkdir()
    (tmp_path / "clean" / "mine.png").write_bytes(b"x")
    with pytest.raises(OverlaySetError, match=r"clean already exists but .* holds no overlay set"):
        write_overlay_set(tmp_path, _samples(1), {})
    assert (tmp_path / "clean" / "mine.png").read_bytes() == b"x"
    file = tmp_path / "file"
    file.write_text("f")
    with pytest.raises(OverlaySetError, match="is a file, not a folder"):
        write_overlay_set(file, _samples(1), {})


def test_soft_mask_binarised(tmp_path: Path) -> None:
    s = _samples(1)[0]
    s["overlay_mask"] = torch.linspace(0, 1, 16).view(1, 1, 16).expand(1, 16, 16).clone()
    ds = OverlaySet(write_overlay_set(tmp_path, [s], {}))
    m = ds[0]["overlay_mask"]
    assert set(m.unique().tolist()) == {0.0, 1.0}
    assert torch.equal(m, (s["overlay_mask"] >= 0.5).float())


@pytest.mark.parametrize(
    ("patch", "match"),
    [
        ({"overlay_mask": torch.zeros(3, 16, 16)}, "overlay_mask"),
        ({"overlay": torch.zeros(3, 8, 8)}, "must share H, W"),
        ({"class_name": ""}, "class_name"),
        ({"record": {"bad": object()}}, "record"),
    ],
)
def test_writer_rejects_bad_samples(tmp_path: Path, patch: dict, match: str) -> None:
    s = {**_samples(1)[0], **patch}
    with pytest.raises(OverlaySetError, match=match):
        write_overlay_set(tmp_path, [s], {})
    assert not (tmp_path / "manifest.json").exists()


def test_writer_rejects_mixed_sizes_and_empty(tmp_path: Path) -> None:
    with pytest.raises(OverlaySetError, match="sample 1 is 8x8"):
        write_overlay_set(tmp_path / "a", [_samples(1, 16)[0], _samples(1, 8)[0]], {})
    with pytest.raises(OverlaySetError, match="no samples"):
        write_overlay_set(tmp_path / "b", [], {})


def test_reader_errors_name_the_file(tmp_path: Path) -> None:
    with pytest.raises(OverlaySetError, match=r"manifest\.json: not found"):
        OverlaySet(tmp_path)
    root = write_overlay_set(tmp_path / "s", _samples(2), {})
    with pytest.raises(OverlaySetError, match="class 'dog' not in this set; it holds car, person"):
        OverlaySet(root, class_name="dog")
    (root / "overlay/000001.png").unlink()
    with pytest.raises(OverlaySetError, match=r"000001.*overlay/000001\.png"):
        OverlaySet(root)
    (root / "manifest.json").write_text("{not json")
    with pytest.raises(OverlaySetError, match="not valid JSON"):
        OverlaySet(root)
    (root / "manifest.json").write_text(json.dumps({"blindkit_overlay_set": 2}))
    with pytest.raises(OverlaySetError, match="not a blindkit overlay set"):
        OverlaySet(root)


def test_reader_corrupt_or_resized_png(tmp_path: Path) -> None:
    root = write_overlay_set(tmp_path, _samples(2), {})
    (root / "clean/000000.png").write_bytes(b"\x89PNG garbage")
    cv2.imwrite(str(root / "mask/000001.png"), np.zeros((8, 8), np.uint8))
    ds = OverlaySet(root)
    with pytest.raises(OverlaySetError, match=r"clean/000000\.png: not a readable image"):
        ds[0]
    with pytest.raises(
        OverlaySetError, match=r"mask/000001\.png: is 8x8 but the manifest says 16x16"
    ):
        ds[1]
