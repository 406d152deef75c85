r"""Trace a Siamese training: loss terms, gradient norm and codebook every 25 steps.

The measurement behind ``docs/blindness.md`` ("why the paper's form collapses"): it trains
``BlindTask`` (or the non-blind ``VQVAETask``) on a COCO128 recipe with the CPU network,
records every 25 steps the logged loss terms, the perplexities and the gradient norm before
clipping, and scores ``D(E(x_c'))`` against ``x_c`` on the recipe's held-out backgrounds
(PSNR inside and outside M, Telea inside M, latent shift ratio). It prints one JSON line and
writes the whole trace to ``--out``::

    OMP_NUM_THREADS=1 python tools/diagnose_siamese.py --task blind --steps 600 \
        --args '{"latent_loss": "l1", "overlay_area": "mask", "omega_warmup": 0, \
        "omega_ramp": 0}' --out runs/diag/paper.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import torch

from blindkit.data.datamodule import BlindDataModule
from blindkit.data.recipe_data import datamodule_from_recipes
from blindkit.evaluation.baselines import OpenCVInpainter
from blindkit.models.vqvae2 import VQVAE2
from blindkit.tasks import BlindTask, VQVAETask
from blindkit.tasks.collapse import latent_shift_ratio

NET = dict(channels=64, res_blocks=2, res_channels=32, embed_dim=32, num_codes=256)


class _Trace(pl.Callback):
    def __init__(self, every: int) -> None:
        self.every, self.rows = every, []  # type: ignore[var-annotated]

    def on_before_optimizer_step(self, trainer: pl.Trainer, module: Any, opt: Any) -> None:
        if trainer.global_step % self.every:
            return
        sq = [p.grad.float().pow(2).sum() for p in module.parameters() if p.grad is not None]
        row = {k: float(v) for k, v in trainer.callback_metrics.items() if k.startswith("train/")}
        row.update(step=trainer.global_step, grad_norm=float(torch.stack(sq).sum().sqrt()))
        self.rows.append(row)


@torch.no_grad()
def _score(net: VQVAE2, dm: BlindDataModule) -> dict[str, float]:
    net.eval()
    telea = OpenCVInpainter("telea", 3.0)
    vals: dict[str, list[float]] = {"inside": [], "outside": [], "telea_inside": []}
    ratios = []
    for batch in dm.val_dataloader():
        batch, _ = dm.compose(batch, train=False)
        x_c, x_o = batch["image"].float(), batch["overlay"].float()
        m = (batch["overlay_mask"] > 0.5).float()
        recon, enc_o = net(x_o, update=False)
        enc_c = net.encode(x_c, update=False)
        ratios.append(float(latent_shift_ratio(enc_c.latent(), enc_o.latent())))
        for key, pred, w in (
            ("inside", recon.float().clamp(0, 1), m),
            ("outside", recon.float().clamp(0, 1), 1 - m),
            ("telea_inside", telea(x_o, m).float(), m),
        ):
            mse = ((pred - x_c) ** 2 * w).sum((1, 2, 3)) / (w.sum((1, 2, 3)) * 3).clamp_min(1)
            vals[key] += (10 * torch.log10(1 / mse.clamp_min(1e-10))).tolist()
    out = {f"psnr_{k}": sum(v) / len(v) for k, v in vals.items() if v}
    out["shift_ratio"] = sum(ratios) / len(ratios)
    out["n_images"] = float(len(vals["inside"]))
    return out


def main() -> None:
    """Parse the arguments, train, score, print the summary and write the trace."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recipe", default="experiments/coco_person_blind")
    ap.add_argument("--task", choices=["blind", "vqvae"], default="blind")
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--args", default="{}", help="BlindTask arguments as JSON")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args()
    torch.set_num_threads(1)
    pl.seed_everything(a.seed)
    dm = datamodule_from_recipes([a.recipe])
    assert isinstance(dm, BlindDataModule)
    dm.num_workers, dm.persistent_workers = 0, False
    net = VQVAE2(**NET)
    kwargs = json.loads(a.args)
    task = (
        BlindTask(net, grid_size=0, **kwargs) if a.task == "blind" else VQVAETask(net, grid_size=0)
    )
    trace = _Trace(25)
    t0 = time.perf_counter()
    pl.Trainer(
        max_steps=a.steps,
        accelerator="cpu",
        precision="bf16-mixed",
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        limit_val_batches=0,
        callbacks=[trace],
    ).fit(task, dm)
    summary: dict[str, Any] = {"task": a.task, "args": kwargs, "steps": a.steps, **_score(net, dm)}
    summary["wall_s"] = round(time.perf_counter() - t0, 1)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps({"summary": summary, "trace": trace.rows}, indent=1))
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
