"""``--ckpt_path`` through the ``blindkit`` command line (not the Trainer): a checkpoint that
blindkit wrote resumes and re-validates; one that names another model is refused."""

import sys
from pathlib import Path

import pytest
import torch

from blindkit.checkpoint import NET_CONFIG_KEY, load_vqvae
from blindkit.cli import main

# 32 training images in batches of 8: 4 steps an epoch. No validation: Lightning 2.6 counts
# an extra epoch when it resumes from a checkpoint saved at the end of a validation.
RUN = ["--config", "tiny_blind", "--trainer.limit_val_batches", "0", "--trainer.max_steps", "8"]


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # validate and test write config.yaml into the working folder


def _fit(root: Path, *extra: str) -> int:
    return main(["fit", *RUN, "--trainer.default_root_dir", str(root), *extra])


def _one_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    errors = [ln for ln in err if ln.startswith("blindkit: error: ")]
    assert len(errors) == 1 and "Traceback" not in "\n".join(err), err
    return errors[0]


@pytest.fixture(scope="module")
def half(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A checkpoint written by ``blindkit fit`` after one of two epochs (same schedule)."""
    root = tmp_path_factory.mktemp("half")
    assert _fit(root, "--trainer.max_epochs", "1") == 0
    (ckpt,) = root.rglob("last.ckpt")
    return ckpt


def _edited(src: Path, dst: Path, edit) -> Path:
    ckpt = torch.load(src, weights_only=True)
    edit(ckpt)
    torch.save(ckpt, dst)
    return dst


def test_fit_resumes_through_the_cli_to_the_weights_of_an_uninterrupted_run(tmp_path, half):
    saved = torch.load(half, weights_only=True)
    assert saved["global_step"] == 4 and "net_config" not in saved["hyper_parameters"]
    assert saved[NET_CONFIG_KEY]["channels"] == 32 and "blindkit_collapse_monitor" in saved
    assert _fit(tmp_path / "full") == 0
    assert _fit(tmp_path / "resumed", "--ckpt_path", str(half)) == 0
    (full,) = (tmp_path / "full").rglob("last.ckpt")
    (resumed,) = (tmp_path / "resumed").rglob("last.ckpt")
    a = torch.load(full, weights_only=True)
    b = torch.load(resumed, weights_only=True)
    assert a["global_step"] == b["global_step"] == 8
    assert a["state_dict"].keys() == b["state_dict"].keys()
    assert "siamese_scale" in b["state_dict"]
    for key, value in a["state_dict"].items():
        assert torch.allclose(value.float(), b["state_dict"][key].float(), atol=1e-6), key
    # ...and the resumed run really trained on from step 4.
    w = "net.enc_b.net.0.weight"
    assert not torch.equal(saved["state_dict"][w], b["state_dict"][w])
    assert load_vqvae(resumed).config == saved[NET_CONFIG_KEY]


@pytest.mark.parametrize("command", ["validate", "test"])
def test_validate_and_test_read_a_checkpoint_blindkit_wrote(half, command, capsys):
    assert main([command, "--config", "tiny_blind", "--ckpt_path", str(half)]) == 0
    assert "note" not in capsys.readouterr().err  # the same recipe: nothing differs


def test_a_checkpoint_written_before_blindkit_net_config_still_loads(tmp_path, half):
    def old_format(ckpt):
        ckpt["hyper_parameters"]["net_config"] = ckpt.pop(NET_CONFIG_KEY)

    old = _edited(half, tmp_path / "old.ckpt", old_format)
    assert load_vqvae(old).config["channels"] == 32
    assert main(["validate", "--config", "tiny_blind", "--ckpt_path", str(old)]) == 0


def test_a_checkpoint_naming_another_class_is_refused_and_nothing_is_imported(
    tmp_path, half, capsys
):
    module = "blindkit_test_never_imported"

    def other_class(ckpt):
        ckpt["hyper_parameters"]["_class_path"] = f"{module}.Task"

    bad = _edited(half, tmp_path / "other.ckpt", other_class)
    assert main(["fit", *RUN, "--ckpt_path", str(bad)]) == 2
    line = _one_error(capsys)
    assert str(bad) in line and f"'{module}.Task'" in line
    assert "blindkit.tasks.blind.BlindTask" in line
    assert module not in sys.modules


def test_other_arguments_in_the_checkpoint_are_noted_and_the_recipe_wins(tmp_path, half, capsys):
    def other_omega(ckpt):
        ckpt["hyper_parameters"]["omega"] = 7.0
        ckpt["hyper_parameters"]["net"] = {"class_path": "blindkit_test_never_imported.Net"}

    bad = _edited(half, tmp_path / "omega.ckpt", other_omega)
    assert main(["validate", "--config", "tiny_blind", "--ckpt_path", str(bad)]) == 0
    notes = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("blindkit: note")]
    assert len(notes) == 1 and "omega (checkpoint 7.0, recipe 0.15)" in notes[0], notes
    assert "blindkit_test_never_imported" not in sys.modules


def test_a_checkpoint_of_other_sizes_is_one_line(half, capsys):
    size = "--model.init_args.net.init_args.channels=16"
    assert main(["validate", "--config", "tiny_blind", size, "--ckpt_path", str(half)]) == 2
    line = _one_error(capsys)
    assert str(half) in line and "channels (checkpoint 32, recipe 16)" in line


@pytest.mark.parametrize(
    ("edit", "expected"),
    [
        (lambda c: c.update(hyper_parameters=[1, 2]), "'hyper_parameters' must be a mapping"),
        (lambda c: c.update(state_dict=3), "'state_dict' must be a mapping"),
        (lambda c: c["state_dict"].pop("net.dec.net.0.weight"), "1 missing: net.dec.net.0.weight"),
    ],
)
def test_malformed_resume_checkpoints_are_one_line(tmp_path, half, capsys, edit, expected):
    bad = _edited(half, tmp_path / "bad.ckpt", edit)
    assert main(["validate", "--config", "tiny_blind", "--ckpt_path", str(bad)]) == 2
    line = _one_error(capsys)
    assert str(bad) in line and expected in line, line


class _Payload:
    def __reduce__(self):
        return (sys.exit, ("the payload ran",))


def test_a_checkpoint_with_a_pickle_payload_is_refused_before_lightning_reads_it(tmp_path, capsys):
    bad = tmp_path / "payload.ckpt"
    torch.save({"state_dict": {}, "hyper_parameters": {"x": _Payload()}}, bad)
    assert main(["fit", *RUN, "--ckpt_path", str(bad)]) == 2
    line = _one_error(capsys)
    assert str(bad) in line and "refused by the safe loader" in line and "trusted" not in line


def test_a_missing_checkpoint_is_one_line(tmp_path, capsys):
    missing = tmp_path / "nope.ckpt"
    assert main(["validate", "--config", "tiny_blind", "--ckpt_path", str(missing)]) == 2
    assert f"checkpoint {missing} does not exist" in _one_error(capsys)


# blind-pairs (BlindDataModule) with augmentation and natural images: 40 generated backgrounds
# in batches of 8, 5 steps an epoch. The omega schedule is off, so a run cut at step 7 (in the
# middle of the second epoch) has the schedule of the full 12-step run.
BLIND_PAIRS = """
blindkit_recipe: 1
seed_everything: 0
trainer: {accelerator: cpu, devices: 1, logger: false, enable_progress_bar: false,
          limit_val_batches: 0}
model:
  class_path: blind
  init_args:
    omega_warmup: 0.0
    omega_ramp: 0.0
    net:
      class_path: vqvae2
      init_args: {channels: 16, res_blocks: 1, res_channels: 8, embed_dim: 8, num_codes: 16}
data:
  class_path: blind-pairs
  init_args:
    sources:
      - class_path: shapes
        init_args: {backgrounds: 32, held_out_backgrounds: 8, objects: 16, held_out_objects: 4,
                    natural: true, size: 32}
    class_set: {class_path: classes, init_args: {names: [shape]}}
    held_out: {class_path: blindkit.data.source.HeldOutSplit, init_args: {fraction: 0.0}}
    image_size: 32
    cutout_size: 32
    batch_size: 8
    natural_ratio: 0.5
"""


def test_blind_pairs_resumes_mid_epoch_to_the_weights_of_an_uninterrupted_run(tmp_path):
    recipe = tmp_path / "pairs.yaml"
    recipe.write_text(BLIND_PAIRS)

    def fit(root: str, steps: int, *extra: str) -> dict:
        args = ["--config", str(recipe), "--trainer.max_steps", str(steps)]
        assert main(["fit", *args, "--trainer.default_root_dir", root, *extra]) == 0
        (last,) = (tmp_path / root).rglob("last.ckpt")
        return torch.load(last, weights_only=True)

    full = fit("full", 12)
    half = fit("half", 7)
    assert half["global_step"] == 7
    assert half["BlindDataModule"] == {"epoch": 1, "batches": 2}  # mid-epoch
    (half_path,) = (tmp_path / "half").rglob("last.ckpt")
    resumed = fit("resumed", 12, "--ckpt_path", str(half_path))
    assert full["global_step"] == resumed["global_step"] == 12
    for key, value in full["state_dict"].items():
        assert torch.allclose(value.float(), resumed["state_dict"][key].float(), atol=1e-6), key
    w = "net.enc_b.net.0.weight"
    assert not torch.equal(half["state_dict"][w], resumed["state_dict"][w])
