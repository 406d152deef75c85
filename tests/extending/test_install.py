"""Real installs: a plugin's entry point is discovered, and recipes ship inside the wheel.

Both build from copies in ``tmp_path`` (nothing is written into the repository) with the
test environment's own setuptools (``--no-build-isolation``: no download), install with
``--target`` into ``tmp_path`` and run ``blindkit`` in a subprocess whose ``PYTHONPATH``
points there.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

from extending_helpers import PLUGINS_DIR, REPO

IGNORE = shutil.ignore_patterns("__pycache__", "*.egg-info", "build", "dist", "*.pyc")


def _pip(*args: str) -> None:
    cmd = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q", *args]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr


def _blindkit(site: Path, code: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(site), "BLINDKIT_PLUGINS": "", "OMP_NUM_THREADS": "1"}
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=cwd, timeout=300
    )


def test_installed_plugin_entry_point_is_discovered(tmp_path: Path) -> None:
    src = shutil.copytree(PLUGINS_DIR / "occluders", tmp_path / "occluders", ignore=IGNORE)
    site = tmp_path / "site"
    _pip("install", "--no-deps", "--no-build-isolation", "--target", str(site), str(src))
    assert (site / "blindkit_occluders" / "source.py").is_file()
    done = _blindkit(
        site, "from blindkit.cli import main; raise SystemExit(main(['plugins', 'list']))", tmp_path
    )
    assert done.returncode == 0, done.stderr
    line = next(ln for ln in done.stdout.splitlines() if ln.startswith("procedural-occluders"))
    assert "overlay_source" in line and "plugin:occluders (blindkit_occluders)" in line
    assert "blindkit_occluders.source.ProceduralOccluders" in line
    assert "place-recognition" not in done.stdout  # only what is installed is discovered


def test_recipes_ship_in_the_wheel(tmp_path: Path) -> None:
    tree = tmp_path / "blindkit_src"
    tree.mkdir()
    shutil.copy(REPO / "pyproject.toml", tree)
    for name in ("src", "recipes"):
        shutil.copytree(REPO / name, tree / name, ignore=IGNORE)
    for extra in ("README.md", "LICENSE"):
        if (REPO / extra).is_file():
            shutil.copy(REPO / extra, tree)
    wheels, site = tmp_path / "wheels", tmp_path / "site"
    _pip("wheel", "--no-deps", "--no-build-isolation", "-w", str(wheels), str(tree))
    (wheel,) = wheels.glob("blindkit-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert "blindkit/recipes/quickstart.yaml" in names
    assert "blindkit/experiments/presets/carpark.yaml" in names  # the presets load from it
    _pip("install", "--no-deps", "--target", str(site), str(wheel))
    code = (
        "import blindkit, sys\n"
        "from blindkit.cli import main\n"
        "print('FILE', blindkit.__file__)\n"
        "assert main(['recipe', 'list']) == 0\n"
        "print('---')\n"
        "assert main(['recipe', 'show', 'quickstart']) == 0\n"
        "print('---')\n"
        "assert main(['recipe', 'show', 'coco_vehicles_blind', '--resolved']) == 0\n"
    )
    done = _blindkit(site, code, tmp_path)
    assert done.returncode == 0, done.stderr
    head = done.stdout.splitlines()[0]
    assert str(site) in head  # the installed copy, not the repository's
    parts = done.stdout.split("---\n")
    listing, shown, resolved = parts[0], parts[1], parts[2]
    for name in (
        "quickstart",
        "experiments/coco_person_blind",
        "model/blind_cpu",
        "trainer/cpu",
        "data/coco_car",
    ):
        assert f"\n{name} " in listing or listing.startswith(f"{name} "), name
    assert shown == (REPO / "recipes" / "quickstart.yaml").read_text()
    assert "blindkit.data.class_sets.Vehicles" in resolved and "compose" not in resolved
