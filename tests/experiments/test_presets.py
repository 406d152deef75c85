"""The YAML preset reader: shipped presets load, bad files name the file, preset and key."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest

from blindkit.errors import BlindkitError
from blindkit.experiments.carpark_presets import PRESETS as CARPARK
from blindkit.experiments.presets import PresetError, load_presets
from blindkit.experiments.quickstart import PRESETS as QUICKSTART


@dataclass(frozen=True)
class _P:
    name: str
    size: int
    lr: float
    widths: tuple[int, int]
    threads: int | None
    recipe: str = "x"


def _load(tmp_path: Path, text: str) -> dict[str, _P]:
    (tmp_path / "p.yaml").write_text(text)
    return load_presets(_P, "p.yaml", folder=tmp_path)


def test_shipped_presets_have_their_names_and_types() -> None:
    assert list(CARPARK) == ["small", "fast", "paper", "smoke", "smoke_fast"]
    assert list(QUICKSTART) == ["default", "tiny"]
    assert all(p.name == k for k, p in {**CARPARK, **QUICKSTART}.items())
    small = CARPARK["small"]
    assert small.posenet_widths == (16, 32, 64, 128) and isinstance(small.posenet_widths, tuple)
    assert small.pose_lr == 3e-4 and isinstance(small.run_spacing, float)
    assert CARPARK["paper"].threads is None and CARPARK["smoke"].floors == 3
    assert QUICKSTART["default"].recipe == "quickstart" and QUICKSTART["tiny"].eval_batch == 8


def test_values_are_converted_to_the_fields_types(tmp_path: Path) -> None:
    (p,) = _load(tmp_path, "a: {size: 3, lr: 1, widths: [1, 2], threads: null}\n").values()
    assert p == _P("a", 3, 1.0, (1, 2), None) and isinstance(p.lr, float)


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        (
            "a: {size: 3, lr: 1, widths: [1, 2], threads: 1, colour: red}\n",
            "'a': unknown key 'colour'",
        ),
        ("a: {size: 3, widths: [1, 2], threads: 1}\n", "'a': missing key 'lr'"),
        ("a: {size: 3.5, lr: 1, widths: [1, 2], threads: 1}\n", "'a', key 'size'"),
        ("a: {size: true, lr: 1, widths: [1, 2], threads: 1}\n", "'a', key 'size'"),
        ("a: {size: 3, lr: 1e-4, widths: [1, 2], threads: 1}\n", "'a', key 'lr'"),
        ("a: {size: 3, lr: 1, widths: [1, 2, 3], threads: 1}\n", "'a', key 'widths'"),
        ("a: {size: 3, lr: 1, widths: [1, 2], threads: x}\n", "'a', key 'threads'"),
        ("a: [1]\n", "'a': expected a mapping"),
        ("[1, 2]\n", "expected a mapping of preset names"),
        ("a: {size: [\n", "cannot read presets"),
    ],
)
def test_bad_files_name_the_file_preset_and_key(tmp_path: Path, text: str, needle: str) -> None:
    with pytest.raises(PresetError, match=r"p\.yaml") as info:
        _load(tmp_path, text)
    assert needle in str(info.value) and "\n" not in str(info.value)
    assert isinstance(info.value, BlindkitError) and isinstance(info.value, ValueError)
