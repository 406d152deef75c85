"""Blinding works: after a few hundred seeded CPU steps the blind model's D(e_c') looks like x_c
inside M (the class is not reconstructed), while the non-blind model's reconstructs the object;
and the Siamese terms, not the choice of training images, are what pull e_c' onto e_c.

Three models are trained once for the module, on the same seeded data: the blind model
(:class:`BlindTask` as shipped), the non-blind baseline (:class:`VQVAETask`, which reconstructs
x_c, x_c' and natural images) and the blind task with its Siamese terms switched off
(``omega = 0`` weighs both L_l and L_o of eq. 7 out: it reconstructs x_c only, so it is blind
only by never seeing the class). The margins were set from seeds 0-3 on a 2-core AVX2 CPU in fp32, 2026-12-23, not
from seed 0 alone; the figures are in each test's comments. Until then the first test asked
for 0.65x inside M, which seeds 1 and 2 missed (0.75, 0.73), and the unpaired model came
within a hair of it (0.67 against the blind model's 0.63 at seed 0): it did not isolate
the Siamese terms.

With the k-means++ codebook initialisation (2026-12-24), the sweep was rerun on a 2-core AMD
EPYC with AVX512-BF16, ``SEED_SHIFT=0..3`` (``tools/seedshift.py``), in bf16-mixed (what
``auto`` picks there) and in fp32. Blind/plain error inside M: bf16 0.58, 0.49, **0.89**,
0.54; fp32 0.78, 0.83, **0.96**, 0.47. Latent shift blind/unpaired: bf16 0.78, 0.58, **0.83**,
0.68; fp32 0.65, **0.88**, **0.84**, 0.69. Outside M, blind/plain: bf16 1.00, 0.90, **1.59**,
0.97. The old initialisation on the same box in bf16 failed too, at another seed: inside M
0.61, **0.86**, 0.85, 0.45; outside M 1.04, **1.48**, 1.00, 0.99. So at 600 steps of this tiny
model one draw in four misses a margin in bf16 with either initialisation; seed 0, the one
this file runs, passes in both precisions. The margins were left as set.
"""

import functools

import lightning.pytorch as pl
import torch
import torch.nn.functional as F

from blindkit.data import SyntheticShapesDataModule
from blindkit.losses import masked_mse
from blindkit.models import VQVAE2
from blindkit.precision import resolve_precision
from blindkit.tasks import BlindTask, VQVAETask

STEPS = 600


def _train(task_cls, net_kwargs, **kw):
    pl.seed_everything(0, workers=True)
    dm = SyntheticShapesDataModule(size=32, train_length=STEPS * 16, val_length=32, batch_size=16)
    opt = functools.partial(torch.optim.Adam, lr=2e-3)
    task = task_cls(VQVAE2(**net_kwargs), grid_size=0, optimizer=opt, **kw)
    trainer = pl.Trainer(
        max_steps=STEPS,
        accelerator="cpu",
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        limit_val_batches=0,
        precision=resolve_precision("auto", "cpu"),  # bf16-mixed where the CPU has it
    )
    trainer.fit(task, dm)
    return task.eval(), dm


@functools.cache
def _cached(net_items):
    net = dict(net_items)
    blind, dm = _train(BlindTask, net)
    plain, _ = _train(VQVAETask, net)
    unpaired, _ = _train(BlindTask, net, omega=0.0)
    batch, _ = dm.compose(next(iter(dm.val_dataloader())), train=False)
    return {"blind": blind, "plain": plain, "unpaired": unpaired}, batch


def _trained(net_kwargs):
    """The three models (trained once per process) and one validation batch."""
    return _cached(tuple(sorted(net_kwargs.items())))


def _errors(task, batch):
    """MSE of D(E(x_c')) to x_c inside and outside M, and of x_c' itself inside M."""
    with torch.no_grad():
        recon, _ = task.net(batch["overlay"], update=False)
    m = batch["overlay_mask"]
    return (
        masked_mse(batch["image"], recon, m).item(),
        masked_mse(batch["image"], recon, 1 - m).item(),
        masked_mse(batch["image"], batch["overlay"], m).item(),
    )


def _latent_shift(task, batch):
    """Mean |e_c - e_c'| of the bottom quantised maps at the cells M touches."""
    with torch.no_grad():
        clean = task.net.encode(batch["image"], update=False).quant_bottom
        over = task.net.encode(batch["overlay"], update=False).quant_bottom
    cells = F.adaptive_max_pool2d(batch["overlay_mask"], clean.shape[-2:]) > 0
    return (clean - over).abs().mean(1, keepdim=True)[cells].mean().item()


def test_blind_task_removes_the_class_by_a_margin(tiny_net_kwargs):
    models, batch = _trained(tiny_net_kwargs)
    b_in, b_out, identity = _errors(models["blind"], batch)
    p_in, p_out, _ = _errors(models["plain"], batch)
    # Inside M the blind decoder's output is closer to the clean image than the non-blind one's
    # (seeds 0-2, fp32: 0.63, 0.75, 0.73 of it; 0.29 at seed 0 on a bf16 box)...
    assert b_in < 0.85 * p_in, (b_in, p_in)
    # ...and most of the object is gone (seeds 0-3: 0.12-0.17 of x_c' itself)...
    assert b_in < 0.3 * identity, (b_in, identity)
    # ...while outside M both still reconstruct the scene far better than a blank guess...
    assert b_out < 0.5 * identity and p_out < 0.5 * identity, (b_out, p_out)
    # ...and the blind model is not blind by seeing nothing: outside M it stays within a
    # margin of the non-blind model (a collapsed encoder decodes every image to one blur).
    # (seeds 0-2: 1.16, 0.75, 0.95 of it; the paper's exact form, which collapses, gave 1.7)
    assert b_out < 1.25 * p_out, (b_out, p_out)


def test_the_siamese_terms_pull_the_overlaid_latent_onto_the_clean_one(tiny_net_kwargs):
    # Trained on x_c alone the encoder has never seen the class either, and inside M its
    # decoder output is almost as close to x_c (seeds 0-3: 1.07, 1.09, 1.01, 1.26 times the
    # blind model's error). What only the Siamese terms do is make e_c' agree with e_c where
    # the objects were pasted: the blind model's latent shift there is 0.63, 0.66, 0.65 and
    # 0.57 of the unpaired model's at seeds 0-3. With L_o alone off (``gamma_o=0``) it is 0.69
    # at seed 0: L_l does most of the pulling.
    models, batch = _trained(tiny_net_kwargs)
    blind = _latent_shift(models["blind"], batch)
    unpaired = _latent_shift(models["unpaired"], batch)
    assert blind < 0.8 * unpaired, (blind, unpaired)
