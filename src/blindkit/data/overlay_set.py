"""Fixed evaluation overlay sets: (x_c, x_c', M) written once as PNGs, evaluated many times.

§IV-B of the paper scores blindness on "a fixed unseen dataset for each class with randomized
overlays". Such a set is a folder::

    out_dir/clean/000000.png     x_c, 8-bit RGB
    out_dir/overlay/000000.png   x_c', 8-bit RGB
    out_dir/mask/000000.png      M, 8-bit gray, 0 or 255
    out_dir/manifest.json        {"blindkit_overlay_set": 1, "classes": [...], "size": [H, W],
                                  "seed": int | null, "meta": {...},
                                  "samples": [{"id", "class_name", "clean", "overlay", "mask",
                                               "record"}, ...]}

``record`` is whatever the writer knew about a sample (source image id and file, object ids,
transform parameters), kept for provenance. Figures computed on the same folder compare across
runs and models.

Example:
    >>> import torch, tempfile
    >>> x = torch.rand(3, 16, 16); m = torch.zeros(1, 16, 16); m[:, 4:8, 4:8] = 1
    >>> s = {"image": x, "overlay": x * (1 - m) + m, "overlay_mask": m,
    ...      "class_name": "car", "record": {"image_id": 7}}
    >>> root = write_overlay_set(tempfile.mkdtemp(), [s], {"source": "doctest"})
    >>> ds = OverlaySet(root)
    >>> ds.classes, len(ds), ds[0]["overlay_mask"].sum().item()
    (['car'], 1, 16.0)
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, TypedDict

from torch import Tensor
from torch.utils.data import Dataset

from blindkit.data.errors import DataError, OverlaySetError
from blindkit.data.io import read_image, write_png
from blindkit.data.masks import read_mask
from blindkit.files import os_reason, shown
from blindkit.outputs import move_into, sibling

__all__ = [
    "FORMAT_VERSION",
    "MANIFEST",
    "OverlaySet",
    "OverlaySetError",
    "OverlaySetItem",
    "check_overlay_set_out",
    "write_overlay_set",
]

MANIFEST = "manifest.json"
FORMAT_VERSION = 1
_SAMPLE_KEYS = ("id", "class_name", "clean", "overlay", "mask")
_SET_FOLDERS = ("clean", "overlay", "mask")


class OverlaySetItem(TypedDict):
    """One item of an :class:`OverlaySet`.

    Keys:
        image: ``(3, H, W)`` x_c in ``[0, 1]``.
        overlay: ``(3, H, W)`` x_c' in ``[0, 1]``.
        overlay_mask: ``(1, H, W)`` binary M (0 or 1).
        id: the sample id (``"000000"``).
        class_name: the class pasted into this sample.
    """

    image: Tensor
    overlay: Tensor
    overlay_mask: Tensor
    id: str
    class_name: str


def _check_tensor(sample_no: int, key: str, value: Any, channels: int) -> Tensor:
    if not isinstance(value, Tensor) or value.ndim != 3 or value.shape[0] != channels:
        shape = tuple(value.shape) if isinstance(value, Tensor) else type(value).__name__
        raise OverlaySetError(
            f"sample {sample_no}: {key!r} must be a ({channels}, H, W) tensor, got {shape}"
        )
    return value


def write_overlay_set(
    out_dir: str | os.PathLike[str],
    samples: Iterable[Mapping[str, Any]],
    meta: Mapping[str, Any] | None = None,
    *,
    seed: int | None = None,
    overwrite: bool = False,
) -> Path:
    """Write an evaluation overlay set folder (format in the module docstring).

    Args:
        out_dir: the folder to write; created if needed.
        samples: dicts with ``image`` (3,H,W), ``overlay`` (3,H,W), ``overlay_mask`` (1,H,W)
            float tensors in ``[0, 1]``, ``class_name`` (str) and ``record`` (a JSON-able dict).
            Soft masks are binarised at 0.5. Every sample must have the same H, W.
        meta: JSON-able description of how the set was made (sources, overlay parameters).
        seed: the seed that drew the set; defaults to ``meta["seed"]`` when present.
        overwrite: replace an existing set in ``out_dir``; otherwise an existing
            ``manifest.json`` is an error (a fixed set is written once). The new set is
            written into a temporary sibling folder and moved into ``out_dir`` only when
            complete, so an interrupted or failed run leaves the old set as it was; other
            files in ``out_dir`` are kept.

    Returns:
        ``out_dir`` as a :class:`~pathlib.Path` (what :class:`OverlaySet` reads).

    Raises:
        OverlaySetError: a sample breaks the format, ``meta``/``record`` is not JSON-able, the
            set is empty, or a set (or a ``clean``/``overlay``/``mask`` folder) already exists
            and ``overwrite`` is false.
    """
    root = Path(out_dir)
    meta = dict(meta or {})
    if seed is None and isinstance(meta.get("seed"), int):
        seed = int(meta["seed"])
    check_overlay_set_out(root, overwrite)
    try:
        json.dumps(meta)
    except (TypeError, ValueError) as exc:
        raise OverlaySetError(f"meta is not JSON-serialisable: {exc}") from exc
    try:
        new = sibling(root, "writing")
    except OSError as exc:
        raise OverlaySetError(f"cannot write beside {shown(root)}: {_reason(exc)}") from exc
    try:
        try:
            _write_samples(new, samples, meta, seed)
            # The manifest last: a folder caught half-way never looks like a complete set.
            move_into(new, root, (*_SET_FOLDERS, MANIFEST))
        except OSError as exc:  # a full disk, a read-only folder: the OS's reason, the set named
            raise OverlaySetError(f"cannot write {shown(root)}: {_reason(exc)}") from exc
    finally:
        shutil.rmtree(new, ignore_errors=True)
    return root


def _reason(exc: OSError) -> str:
    """The OS's reason behind ``exc`` (a :class:`~blindkit.files.FileError` keeps it below)."""
    seen: BaseException | None = exc
    while seen is not None:
        if isinstance(seen, OSError) and seen.errno is not None:
            return os_reason(seen)
        seen = seen.__cause__
    return os_reason(exc)


def check_overlay_set_out(out_dir: str | os.PathLike[str], overwrite: bool = False) -> None:
    """Check, before any work, that a set may be written to ``out_dir``.

    Raises:
        OverlaySetError: ``out_dir`` is a file, or holds a set (or a ``clean``, ``overlay`` or
            ``mask`` folder) and ``overwrite`` is false.
    """
    root = Path(out_dir)
    if root.exists() and not root.is_dir():
        raise OverlaySetError(f"{shown(root)} is a file, not a folder")
    manifest_path = root / MANIFEST
    if manifest_path.exists() and not overwrite:
        raise OverlaySetError(
            f"{shown(manifest_path)} already exists: an evaluation set is written once; "
            "choose a new folder or pass --overwrite (overwrite=True)"
        )
    if not overwrite:
        for name in _SET_FOLDERS:
            if (root / name).exists():
                raise OverlaySetError(
                    f"{shown(root / name)} already exists but {shown(root)} holds no overlay "
                    f"set (no {MANIFEST}); choose a new folder or pass --overwrite "
                    "(overwrite=True)"
                )
    for parent in (root, *root.parents):
        if parent.exists():
            if not parent.is_dir():
                raise OverlaySetError(f"cannot write {shown(root)}: {shown(parent)} is a file")
            break


def _write_samples(
    root: Path, samples: Iterable[Mapping[str, Any]], meta: dict[str, Any], seed: int | None
) -> None:
    """Write the PNGs and ``manifest.json`` of a set into the empty folder ``root``."""
    manifest_path = root / MANIFEST
    size: list[int] | None = None
    entries: list[dict[str, Any]] = []
    for n, s in enumerate(samples):
        image = _check_tensor(n, "image", s.get("image"), 3)
        overlay = _check_tensor(n, "overlay", s.get("overlay"), 3)
        mask = _check_tensor(n, "overlay_mask", s.get("overlay_mask"), 1)
        hw = [int(image.shape[1]), int(image.shape[2])]
        if list(overlay.shape[1:]) != hw or list(mask.shape[1:]) != hw:
            raise OverlaySetError(
                f"sample {n}: image {tuple(image.shape)}, overlay {tuple(overlay.shape)} and "
                f"overlay_mask {tuple(mask.shape)} must share H, W"
            )
        if size is None:
            size = hw
        elif hw != size:
            raise OverlaySetError(
                f"sample {n} is {hw[0]}x{hw[1]} but the set is {size[0]}x{size[1]}"
            )
        class_name = s.get("class_name")
        if not isinstance(class_name, str) or not class_name:
            raise OverlaySetError(f"sample {n}: 'class_name' must be a non-empty str")
        record = dict(s.get("record") or {})
        try:
            json.dumps(record)
        except (TypeError, ValueError) as exc:
            raise OverlaySetError(f"sample {n}: 'record' is not JSON-serialisable: {exc}") from exc
        sid = f"{n:06d}"
        files = {k: f"{k}/{sid}.png" for k in ("clean", "overlay", "mask")}
        write_png(root / files["clean"], image)
        write_png(root / files["overlay"], overlay)
        write_png(root / files["mask"], (mask >= 0.5).float())
        entries.append({"id": sid, "class_name": class_name, **files, "record": record})
    if size is None:
        raise OverlaySetError(f"no samples to write to {root}")
    manifest = {
        "blindkit_overlay_set": FORMAT_VERSION,
        "classes": sorted({e["class_name"] for e in entries}),
        "size": size,
        "seed": seed,
        "meta": meta,
        "samples": entries,
    }
    manifest_path.write_text(json.dumps(manifest, indent=1))


def _load_manifest(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise OverlaySetError(f"{path}: not found; is this a blindkit overlay set folder?")
    try:
        manifest = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise OverlaySetError(f"{path}: not valid JSON ({exc})") from exc
    if not isinstance(manifest, dict) or manifest.get("blindkit_overlay_set") != FORMAT_VERSION:
        raise OverlaySetError(
            f"{path}: not a blindkit overlay set (key 'blindkit_overlay_set' must be "
            f"{FORMAT_VERSION})"
        )
    for key, typ in (("classes", list), ("size", list), ("samples", list), ("meta", dict)):
        if not isinstance(manifest.get(key), typ):
            raise OverlaySetError(f"{path}: key {key!r} must be a {typ.__name__}")
    size = manifest["size"]
    if len(size) != 2 or not all(isinstance(v, int) and v > 0 for v in size):
        raise OverlaySetError(f"{path}: 'size' must be [H, W] positive ints, got {size!r}")
    for i, s in enumerate(manifest["samples"]):
        if not isinstance(s, dict) or not all(isinstance(s.get(k), str) for k in _SAMPLE_KEYS):
            raise OverlaySetError(
                f"{path}: samples[{i}] must be an object with string keys {', '.join(_SAMPLE_KEYS)}"
            )
    return manifest


class OverlaySet(Dataset[OverlaySetItem]):
    """Read an evaluation overlay set folder written by :func:`write_overlay_set`.

    Args:
        root: the folder (or its ``manifest.json``).
        class_name: keep only the samples of this class; ``None`` keeps all.

    Attributes:
        root: the folder.
        manifest: the parsed ``manifest.json``.
        classes: the classes of the whole set (as written), or ``[class_name]`` when filtered.
        samples: the manifest entries of the kept samples.
        size: ``(H, W)``.

    Raises:
        OverlaySetError: the manifest is missing or malformed, names a file that does not
            exist, ``class_name`` is not in the set, or an image does not match ``size``.
    """

    def __init__(self, root: str | os.PathLike[str], class_name: str | None = None) -> None:
        path = Path(root)
        if path.name == MANIFEST and path.is_file():
            path = path.parent
        self.root = path
        self.manifest = _load_manifest(path / MANIFEST)
        all_classes = [str(c) for c in self.manifest["classes"]]
        if class_name is not None and class_name not in all_classes:
            raise OverlaySetError(
                f"{path / MANIFEST}: class {class_name!r} not in this set; it holds "
                f"{', '.join(all_classes) or '(none)'}"
            )
        self.classes = all_classes if class_name is None else [class_name]
        self.size = (int(self.manifest["size"][0]), int(self.manifest["size"][1]))
        self.samples = [
            s
            for s in self.manifest["samples"]
            if class_name is None or s["class_name"] == class_name
        ]
        for s in self.samples:
            for key in ("clean", "overlay", "mask"):
                rel = Path(s[key])
                if rel.is_absolute() or ".." in rel.parts:
                    raise OverlaySetError(
                        f"{path / MANIFEST}: sample {s['id']} names {s[key]!r}, outside the set "
                        "folder (paths are relative to it, without '..')"
                    )
                if not (path / rel).is_file():
                    raise OverlaySetError(
                        f"{path / MANIFEST}: sample {s['id']} names {s[key]!r}, which does not exist"
                    )

    def __len__(self) -> int:
        return len(self.samples)

    def record(self, index: int) -> dict[str, Any]:
        """The provenance record of sample ``index`` (source ids, transform parameters)."""
        return dict(self.samples[index].get("record") or {})

    def _read(self, rel: str, mask: bool) -> Tensor:
        file = self.root / rel
        try:
            x = read_mask(file) if mask else read_image(file)
        except DataError as exc:
            raise OverlaySetError(str(exc)) from exc
        if tuple(x.shape[1:]) != self.size:
            raise OverlaySetError(
                f"{file}: is {x.shape[1]}x{x.shape[2]} but the manifest says "
                f"{self.size[0]}x{self.size[1]}"
            )
        return x

    def __getitem__(self, index: int) -> OverlaySetItem:
        s = self.samples[index]
        return {
            "image": self._read(s["clean"], mask=False),
            "overlay": self._read(s["overlay"], mask=False),
            "overlay_mask": self._read(s["mask"], mask=True),
            "id": s["id"],
            "class_name": s["class_name"],
        }
