"""pyproject.toml lists its packages by hand (recipes/ is mapped into the wheel); a package
created under src/blindkit but not listed there would silently be left out of user installs."""

from pathlib import Path

import tomllib

REPO = Path(__file__).resolve().parents[2]


def test_every_package_is_listed_in_pyproject():
    cfg = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(cfg["packages"])
    found = {
        ".".join(p.parent.relative_to(REPO / "src").parts)
        for p in (REPO / "src" / "blindkit").rglob("__init__.py")
    }
    found.add("blindkit.recipes")
    assert found == listed, f"missing: {sorted(found - listed)}, stale: {sorted(listed - found)}"
    assert cfg["package-dir"]["blindkit.recipes"] == "recipes"
    assert (REPO / "recipes" / "__init__.py").is_file()


def test_constraints_pin_the_cpu_torch_and_pyproject_keeps_a_range():
    deps = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["dependencies"]
    torch_dep = next(d for d in deps if d.startswith("torch"))
    assert ">=" in torch_dep and "==" not in torch_dep
    assert "torch==" in (REPO / "constraints" / "cpu.txt").read_text()
