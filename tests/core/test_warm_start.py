"""``weights=``: a blind fit warm-started from a non-blind checkpoint's network."""

import lightning.pytorch as pl
import pytest
import torch

from blindkit.checkpoint import CheckpointError
from blindkit.data import SyntheticShapesDataModule
from blindkit.models import VQVAE2
from blindkit.tasks import BlindTask, VQVAETask


def _dm():
    return SyntheticShapesDataModule(size=32, train_length=16, val_length=8, batch_size=8)


@pytest.fixture
def nonblind_ckpt(tmp_path, tiny_net_kwargs, quiet_trainer):
    pl.seed_everything(0)
    task = VQVAETask(VQVAE2(**tiny_net_kwargs), grid_size=0)
    trainer = quiet_trainer(max_steps=4, limit_val_batches=0, default_root_dir=tmp_path / "n")
    trainer.fit(task, _dm())
    path = tmp_path / "nonblind.ckpt"
    trainer.save_checkpoint(path)
    return path, {k: v.clone() for k, v in task.net.state_dict().items()}


def test_fit_starts_from_the_checkpoint_network(
    tmp_path, tiny_net_kwargs, nonblind_ckpt, quiet_trainer
):
    path, saved = nonblind_ckpt
    pl.seed_everything(1)
    task = BlindTask(VQVAE2(**tiny_net_kwargs), grid_size=0, weights=str(path))
    fresh = {k: v.clone() for k, v in task.net.state_dict().items()}
    # Nothing is read at construction (evaluation never needs the file).
    assert any(not torch.equal(fresh[k], saved[k]) for k in saved if saved[k].is_floating_point())
    seen = {}

    class _First(pl.Callback):
        def on_train_start(self, trainer, module):
            seen.update({k: v.clone() for k, v in module.net.state_dict().items()})

    quiet_trainer(max_steps=1, limit_val_batches=0, callbacks=[_First()]).fit(task, _dm())
    for k, v in saved.items():
        assert torch.equal(seen[k], v), k
    assert task.global_step == 1  # the step count starts afresh, not at the checkpoint's 4


def test_resume_keeps_its_own_weights(tmp_path, tiny_net_kwargs, nonblind_ckpt, quiet_trainer):
    path, _ = nonblind_ckpt
    pl.seed_everything(1)
    task = BlindTask(VQVAE2(**tiny_net_kwargs), grid_size=0, weights=str(path))
    trainer = quiet_trainer(max_steps=3, limit_val_batches=0, default_root_dir=tmp_path / "b")
    trainer.fit(task, _dm())
    blind_ckpt = tmp_path / "blind.ckpt"
    trainer.save_checkpoint(blind_ckpt)
    trained = {k: v.clone() for k, v in task.net.state_dict().items()}
    path.unlink()  # the warm-start file is not needed to resume (nor read)
    again = BlindTask(VQVAE2(**tiny_net_kwargs), grid_size=0, weights=str(path))
    seen = {}

    class _First(pl.Callback):
        def on_train_start(self, trainer, module):
            seen.update({k: v.clone() for k, v in module.net.state_dict().items()})

    resumed = quiet_trainer(max_steps=4, limit_val_batches=0, callbacks=[_First()])
    resumed.fit(again, _dm(), ckpt_path=blind_ckpt)
    for k, v in trained.items():
        assert torch.equal(seen[k], v), k
    loaded = BlindTask.load_from_checkpoint(blind_ckpt, net=VQVAE2(**tiny_net_kwargs))
    assert loaded.weights == str(path)


def test_mismatched_network_names_the_file_and_key(tmp_path, tiny_net_kwargs, nonblind_ckpt):
    path, _ = nonblind_ckpt
    other = dict(tiny_net_kwargs, num_codes=tiny_net_kwargs.get("num_codes", 16) * 2)
    task = BlindTask(VQVAE2(**other), grid_size=0, weights=str(path))
    with pytest.raises(CheckpointError, match=r"weights .*nonblind\.ckpt.*another shape: .*embed"):
        task.load_weights(path)


def test_missing_or_foreign_file_is_one_clear_error(tmp_path, tiny_net_kwargs):
    task = BlindTask(VQVAE2(**tiny_net_kwargs), grid_size=0)
    with pytest.raises(CheckpointError, match=r"^weights: checkpoint .*nope\.ckpt does not exist"):
        task.load_weights(tmp_path / "nope.ckpt")
    foreign = tmp_path / "head.ckpt"
    torch.save({"state_dict": {"head.weight": torch.zeros(2)}}, foreign)
    with pytest.raises(CheckpointError, match=r"^weights: .*head\.ckpt has no network sizes"):
        task.load_weights(foreign)


def test_non_finite_weights_are_refused(tmp_path, tiny_net_kwargs, nonblind_ckpt):
    path, _ = nonblind_ckpt
    ckpt = torch.load(path, weights_only=True)
    key = next(k for k, v in ckpt["state_dict"].items() if k.startswith("net.") and v.ndim > 1)
    ckpt["state_dict"][key][0] = float("nan")
    bad = tmp_path / "nan.ckpt"
    torch.save(ckpt, bad)
    task = BlindTask(VQVAE2(**tiny_net_kwargs), grid_size=0)
    with pytest.raises(CheckpointError, match=rf"nan\.ckpt: weight '{key[4:]}' holds NaN"):
        task.load_weights(bad)
