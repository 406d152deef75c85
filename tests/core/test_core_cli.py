import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from blindkit.cli import main

REPO = Path(__file__).resolve().parents[2]
TINY = REPO / "recipes" / "experiments" / "tiny_blind.yaml"


def test_fit_writes_a_checkpoint(tmp_path):
    code = main(["fit", "--config", "tiny_blind", "--trainer.default_root_dir", str(tmp_path)])
    assert code == 0
    ckpts = sorted(tmp_path.rglob("*.ckpt"))
    assert [p.name for p in ckpts] == ["epoch=0-step=4.ckpt", "last.ckpt"]  # save_last is on
    from blindkit.checkpoint import load_vqvae

    net = load_vqvae(ckpts[0])
    assert net.config["channels"] == 32
    saved = yaml.safe_load((tmp_path / "config.yaml").read_text())
    assert saved["model"]["class_path"] == "blindkit.tasks.blind.BlindTask"


def _bad_recipe(tmp_path, old, new):
    path = tmp_path / "bad.yaml"
    path.write_text(TINY.read_text().replace(old, new))
    return path


@pytest.mark.parametrize(
    ("old", "new", "expected"),
    [
        ("num_codes: 32", "num_codez: 32", "unknown key 'model.init_args.net.init_args.num_codez'"
         " for blindkit.models.vqvae2.VQVAE2 (did you mean 'num_codes'?)"),
        ("max_steps: 4", "max_stepz: 4", "unknown key 'trainer.max_stepz'"),
        ("class_path: synthetic-shapes", "class_path: synthetic-shape",
         "data.class_path: cannot import 'synthetic-shape'; did you mean synthetic-shapes"),
        ("blindkit_recipe: 1", "blindkit_recipe: 7", "blindkit_recipe: 7 is not supported"),
    ],
)
def test_misspelt_recipe_key_is_one_line(tmp_path, capsys, old, new, expected):
    code = main(["fit", "--config", str(_bad_recipe(tmp_path, old, new))])
    err = capsys.readouterr().err
    assert code == 2
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("blindkit: error: ") and expected in lines[0], lines[0]


def test_misspelt_command_line_key_is_one_line(capsys):
    code = main(["fit", "--config", "tiny_blind", "--model.init_args.omegaa", "2"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "omegaa" in err[0]


def test_unknown_recipe_name_suggests(capsys):
    assert main(["fit", "--config", "tiny_blnd"]) == 2
    assert "did you mean" in capsys.readouterr().err


def test_plugins_list_prints_kind_and_origin(capsys):
    assert main(["plugins", "list", "--kind", "task"]) == 0
    out = capsys.readouterr().out
    assert "blind" in out and "vqvae" in out and "blindkit.tasks.blind.BlindTask" in out


def test_help_and_console_script():
    out = subprocess.run([sys.executable, "-m", "blindkit", "--help"], capture_output=True,
                         text=True, check=True).stdout
    assert "fit" in out and "plugins" in out
