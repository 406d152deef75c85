"""Retrain the decoder of a checkpoint on its frozen encoder: what does the latent still hold?

A blind model's ``D(E(x_c'))`` can lose the class in two places: the encoder may not represent
it, or the decoder, trained by L_o to paint x_c inside M, may paint over what the latent still
says. This tool separates them. It freezes the encoder path (``enc_b``, ``enc_t``, ``dec_t``,
the pre-quantisation convolutions and both codebooks, with no EMA updates and no restarts). It
then trains only the decoder proper (``upsample_t``, ``dec``) for ``--steps`` steps with L_r
alone: ``BlindTask`` at omega 0, so nothing rewards painting the class or removing it. The
latents, and so the shift ratio and the probe, are exactly the checkpoint's. Score the saved
checkpoint with ``blindkit evaluate``. Outside M it says how much of the scene the latent
holds; inside M, how much of the class a decoder can read back from it.

Usage::

    OMP_NUM_THREADS=1 python tools/decoder_probe.py --ckpt BLIND.ckpt --config coco_person_blind \
        --steps 1500 --out runs/probe_blind
    blindkit evaluate --ckpt runs/probe_blind/last.ckpt --overlay-set SET --baseline-ckpt NB.ckpt \
        --out runs/probe_blind/eval

Run the non-blind checkpoint through it too, for the same number of steps, as the control.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import torch

from blindkit.checkpoint import load_vqvae
from blindkit.models.vqvae2 import VQVAE2
from blindkit.tasks import BlindTask

#: The decoder proper: everything after the two codebooks.
DECODER = ("upsample_t.", "dec.")


class _DecoderOnly(BlindTask):
    """``BlindTask`` at omega 0, codebooks never updated, Adam on the decoder only."""

    def compute_losses(self, batch: Any, update: bool | None = None) -> Any:
        return super().compute_losses(batch, update=False)

    def configure_optimizers(self) -> torch.optim.Optimizer:
        return torch.optim.Adam([p for p in self.parameters() if p.requires_grad], lr=3e-4)


def probe_decoder(
    net: VQVAE2, datamodule: pl.LightningDataModule, steps: int, seed: int = 0, **trainer: Any
) -> BlindTask:
    """Train ``net``'s decoder for ``steps`` steps on its frozen encoder; returns the task.

    Raises:
        RuntimeError: a frozen weight or buffer moved (the encoder must stay the checkpoint's).
    """
    pl.seed_everything(seed)
    for name, p in net.named_parameters():
        p.requires_grad = name.startswith(DECODER)
    frozen = {k: v.clone() for k, v in net.state_dict().items() if not k.startswith(DECODER)}
    task = _DecoderOnly(net=net.train(), omega=0.0, omega_warmup=0.0, omega_ramp=0.0, grid_size=0)
    kw: dict[str, Any] = dict(
        accelerator="cpu",
        precision="32-true",
        logger=False,
        enable_checkpointing=False,
        limit_val_batches=0,
        enable_model_summary=False,
    )
    kw.update(trainer)
    pl.Trainer(max_steps=steps, **kw).fit(task, datamodule)
    after = net.state_dict()
    moved = [k for k, v in frozen.items() if not torch.equal(v, after[k])]
    if moved:
        raise RuntimeError(f"the frozen encoder moved: {', '.join(moved[:3])}")
    return task


def main() -> None:
    """Parse the command line, probe the decoder, save ``--out/last.ckpt``."""
    from blindkit.engine import build_datamodule

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--ckpt", required=True, help="VQVAETask or BlindTask checkpoint")
    p.add_argument("--config", default="coco_person_blind", help="recipe with the training data")
    p.add_argument("--steps", type=int, default=1500)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, required=True)
    a = p.parse_args()
    task = probe_decoder(
        load_vqvae(a.ckpt), build_datamodule([a.config]), a.steps, a.seed, enable_progress_bar=True
    )
    a.out.mkdir(parents=True, exist_ok=True)
    assert task.trainer is not None
    task.trainer.save_checkpoint(a.out / "last.ckpt")
    print(f"decoder_probe: {a.out / 'last.ckpt'}")


if __name__ == "__main__":
    main()
