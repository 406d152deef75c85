"""pyproject.toml lists its packages by hand (recipes/ is mapped into the wheel); a package
created under src/blindkit but not listed there would silently be left out of user installs."""

from pathlib import Path

import tomllib

REPO = Path(__file__).resolve().parents[2]


def _folders_with_files(root: Path, prefix: tuple[str, ...]) -> set[str]:
    """Dotted names of ``root`` and its folders that hold a ``.py`` or ``.yaml`` file."""
    out = set()
    for f in [*root.rglob("*.py"), *root.rglob("*.yaml")]:
        if "__pycache__" not in f.parts:
            out.add(".".join(prefix + f.parent.relative_to(root).parts))
    return out


def test_every_package_is_listed_in_pyproject():
    """Every folder that ships files is a listed package (setuptools warns of any other)."""
    cfg = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(cfg["packages"])
    found = _folders_with_files(REPO / "src" / "blindkit", ("blindkit",))
    found |= _folders_with_files(REPO / "recipes", ("blindkit", "recipes"))
    assert found == listed, f"missing: {sorted(found - listed)}, stale: {sorted(listed - found)}"
    assert cfg["package-dir"]["blindkit.recipes"] == "recipes"
    assert (REPO / "recipes" / "__init__.py").is_file()
    data = cfg["package-data"]
    for pkg in found:
        folder = REPO / "recipes" if pkg.startswith("blindkit.recipes") else REPO / "src"
        parts = pkg.split(".")[2:] if pkg.startswith("blindkit.recipes") else pkg.split(".")
        if any((folder.joinpath(*parts)).glob("*.yaml")):
            assert "*.yaml" in data.get(pkg, []), f"{pkg}: its YAML files are not package data"


def test_license_is_an_spdx_string():
    """``project.license`` as a table is deprecated (setuptools warns on every install)."""
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    assert isinstance(project["license"], str)


def test_constraints_pin_the_cpu_torch_and_pyproject_keeps_a_range():
    deps = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["dependencies"]
    torch_dep = next(d for d in deps if d.startswith("torch"))
    assert ">=" in torch_dep and "==" not in torch_dep
    assert "torch==" in (REPO / "constraints" / "cpu.txt").read_text()
