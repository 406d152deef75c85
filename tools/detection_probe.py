"""Is a blind model limited by *finding* the class or by *filling* it? Two diagnostics.

The Siamese objective asks one network to do two things without the mask: find the pasted
object, and encode what lies behind it. This tool trains two variants of ``BlindTask`` that
separate them (``docs/blindness.md``, *Finding the class, not filling it*):

* **Mask given** (``MaskGivenBlindTask`` with ``MaskInputVQVAE2``): the encoder gets M as a
  fourth input channel (empty for x_c, M for x_c', the natural images' own class masks). The
  finding is handed to it; what it still fails to remove inside M is the filling. Its removal
  share bounds what a network of this size learns of the inpainting at this budget.
* **Mask head** (``MaskHeadBlindTask``): the ordinary blind model plus a training-only head
  that predicts M, pooled to the bottom grid, from the bottom encoder's features, with a
  binary cross-entropy of weight ``mask_weight``. :func:`detection_scores` then says how well
  the encoder's features locate the class on held-out images when they are told to.

Usage (the classes are imported by the recipe, so name the tool's folder)::

    export PYTHONPATH=tools
    blindkit fit --config coco_person_blind --allow-import detection_probe \
        --model.class_path detection_probe.MaskGivenBlindTask \
        --model.init_args.net.class_path detection_probe.MaskInputVQVAE2 \
        --trainer.default_root_dir runs/mask_given
    python tools/detection_probe.py score-mask-given --ckpt MG.ckpt --baseline-ckpt NB.ckpt \
        --overlay-set SET
    blindkit fit --config coco_person_blind --allow-import detection_probe \
        --model.class_path detection_probe.MaskHeadBlindTask --trainer.default_root_dir runs/head
    python tools/detection_probe.py detect --ckpt HEAD.ckpt --overlay-set SET

Both print one JSON line. The mask-head checkpoint is an ordinary blind checkpoint for
``blindkit evaluate`` (the head's weights are ignored).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from blindkit.checkpoint import NET_CONFIG_KEY, load_checkpoint, load_vqvae
from blindkit.models.blocks import Decoder
from blindkit.models.vqvae2 import VQVAE2, VQVAE2Encoding
from blindkit.tasks import BlindTask

__all__ = [
    "MaskGivenBlindTask",
    "MaskHeadBlindTask",
    "MaskInputVQVAE2",
    "detection_figures",
    "detection_scores",
    "score_mask_given",
]


class MaskInputVQVAE2(VQVAE2):
    """A VQ-VAE-2 of RGB images whose encoder also reads a mask channel (``channel``).

    Set :attr:`channel` to a ``(B, 1, H, W)`` mask before a call; without one (or with one of
    another batch size) the channel is empty. The decoder draws RGB.
    """

    def __init__(self, **kwargs: Any) -> None:
        kwargs.pop("in_channels", None)
        super().__init__(in_channels=4, **kwargs)
        c = self._config
        self.dec = Decoder(
            2 * self.embed_dim, 3, c["channels"], c["res_blocks"], c["res_channels"], 4
        )
        self.channel: Tensor | None = None

    def encode(
        self, x: Tensor, update: bool | None = None, update_mask: Tensor | None = None
    ) -> VQVAE2Encoding:
        if x.ndim == 4 and x.shape[1] == 3:
            m = self.channel
            if m is None or m.shape[0] != x.shape[0]:
                m = torch.zeros_like(x[:, :1])
            x = torch.cat([x, m.to(x.dtype)], 1)
        return super().encode(x, update, update_mask)


def _arm_masks(batch: Any) -> Tensor:
    """The class mask of every image of the Siamese pass: ``[0 (x_c); M (x_c'); natural]``."""
    m = batch["overlay_mask"]
    parts = [torch.zeros_like(m), m]
    if batch.get("natural") is not None:
        parts.append(batch["natural_mask"])
    return torch.cat(parts)


class MaskGivenBlindTask(BlindTask):
    """``BlindTask`` whose ``MaskInputVQVAE2`` is given each image's class mask as input."""

    def compute_losses(self, batch: Any, update: bool | None = None) -> Any:
        if not isinstance(self.net, MaskInputVQVAE2):
            raise TypeError(
                "MaskGivenBlindTask needs net: detection_probe.MaskInputVQVAE2, got "
                f"{type(self.net).__name__}"
            )
        self.net.channel = _arm_masks(batch)
        try:
            return super().compute_losses(batch, update)
        finally:
            self.net.channel = None


class MaskHeadBlindTask(BlindTask):
    """``BlindTask`` plus a head predicting the class mask from the bottom encoder features.

    Args:
        mask_weight: weight of the head's binary cross-entropy in the total loss.
        *args: ``BlindTask``'s.
        **kwargs: ``BlindTask``'s.
    """

    def __init__(self, *args: Any, mask_weight: float = 1.0, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.mask_weight = float(mask_weight)
        channels = int(self.net.config["channels"])
        self.mask_head = nn.Sequential(
            nn.Conv2d(channels, 32, 3, padding=1), nn.ReLU(), nn.Conv2d(32, 1, 1)
        )
        self._features: Tensor | None = None
        self.net.enc_b.register_forward_hook(self._keep)
        self._loss_m = torch.zeros(())

    def _keep(self, module: nn.Module, args: Any, out: Tensor) -> None:
        self._features = out

    def compute_losses(self, batch: Any, update: bool | None = None) -> Any:
        terms, recon, enc = super().compute_losses(batch, update)
        h = self._features
        assert h is not None  # the forward pass above ran enc_b
        target = F.adaptive_avg_pool2d(_arm_masks(batch).float(), h.shape[-2:])
        loss_m = F.binary_cross_entropy_with_logits(self.mask_head(h).float(), target)
        self._loss_m = loss_m.detach()
        return terms._replace(total=terms.total + self.mask_weight * loss_m), recon, enc

    def training_step(self, batch: Any, batch_idx: int) -> Tensor:
        loss = super().training_step(batch, batch_idx)
        self.log("train/loss_mask_head", self._loss_m, on_step=True, on_epoch=False)
        return loss


def _overlay_set(path: str | Path) -> list[dict[str, Tensor]]:
    from blindkit.data.overlay_set import OverlaySet

    ds = OverlaySet(path)
    return [ds[i] for i in range(len(ds))]


@torch.no_grad()
def score_mask_given(
    ckpt: str | Path, baseline_ckpt: str | Path, overlay_set: str | Path, batch_size: int = 50
) -> dict[str, float | None]:
    """PSNR in and outside M, shift ratio and removal share of a mask-given checkpoint.

    Beside the non-blind baseline and the reference (the baseline fed Telea's inpainting), on
    the same images, with the figures of ``blindkit evaluate``.
    """
    from blindkit.evaluation.baselines import OpenCVInpainter
    from blindkit.evaluation.leakage import LatentLeakage
    from blindkit.evaluation.metrics import RegionMetrics
    from blindkit.experiments.blindness import removal_share

    ck = load_checkpoint(ckpt)
    cfg = dict(ck[NET_CONFIG_KEY])
    net = MaskInputVQVAE2(**cfg)
    net.load_state_dict({k[4:]: v for k, v in ck["state_dict"].items() if k.startswith("net.")})
    net.eval()
    base = load_vqvae(baseline_ckpt).eval()
    telea = OpenCVInpainter("telea", 3.0)
    keys = ("mask_given", "nonblind", "reference")
    images = {k: RegionMetrics() for k in keys}
    leak = {k: LatentLeakage() for k in keys}
    items = _overlay_set(overlay_set)
    for i in range(0, len(items), batch_size):
        chunk = items[i : i + batch_size]
        x_c, x_o, m = (
            torch.stack([it[k] for it in chunk]) for k in ("image", "overlay", "overlay_mask")
        )
        net.channel = m
        recon, e_o = net(x_o, update=False)
        net.channel = None
        pairs = {"mask_given": (recon, net.encode(x_c, update=False), e_o)}
        e_c = base.encode(x_c, update=False)
        r_nb, e_nb = base(x_o, update=False)
        r_ref, e_ref = base(telea(x_o, m), update=False)
        pairs.update(nonblind=(r_nb, e_c, e_nb), reference=(r_ref, e_c, e_ref))
        for k, (r, clean, over) in pairs.items():
            images[k].update(r.float().clamp(0, 1), x_c, m)
            leak[k].update(clean, over, m)
    out: dict[str, float | None] = {}
    for k in keys:
        fig = {region: v.as_dict() for region, v in images[k].compute().items()}
        out[f"{k}_inside"] = fig["inside"]["psnr"]
        out[f"{k}_outside"] = fig["outside"]["psnr"]
        out[f"{k}_shift_ratio"] = leak[k].compute()["latent_shift_ratio"]  # type: ignore[assignment]
    out["removal_share"] = removal_share(
        out["mask_given_inside"], out["nonblind_inside"], out["reference_inside"]
    )
    return out


def detection_figures(prob: Tensor, target: Tensor, seed: int = 0) -> dict[str, float]:
    """How well probabilities ``prob`` find the cells of ``target`` (covered fractions).

    Returns:
        ``bce`` and ``bce_constant`` (the cross-entropy of predicting the mean cover
        everywhere), ``iou`` of ``prob > 0.5`` against ``target > 0.5``, and ``auc``: the
        chance that a cell more than half covered scores above an uncovered one.
    """
    p, t = prob.flatten().float(), target.flatten().float()
    bce = F.binary_cross_entropy(p.clamp(1e-6, 1 - 1e-6), t)
    const = F.binary_cross_entropy(torch.full_like(t, float(t.mean())).clamp(1e-6, 1 - 1e-6), t)
    hard, pred = t > 0.5, p > 0.5
    union = int((pred | hard).sum())
    pos, neg = p[hard], p[t == 0]
    if len(pos) == 0 or len(neg) == 0:
        auc = float("nan")
    else:
        g = torch.Generator().manual_seed(seed)
        pos = pos[torch.randperm(len(pos), generator=g)[:2000]]
        neg = neg[torch.randperm(len(neg), generator=g)[:20000]]
        auc = float(
            (pos[:, None] > neg[None]).float().mean()
            + 0.5 * (pos[:, None] == neg[None]).float().mean()
        )
    return {
        "bce": float(bce),
        "bce_constant": float(const),
        "iou": int((pred & hard).sum()) / union if union else float("nan"),
        "auc": auc,
    }


@torch.no_grad()
def detection_scores(ckpt: str | Path, overlay_set: str | Path) -> dict[str, float]:
    """:func:`detection_figures` of a ``MaskHeadBlindTask`` checkpoint's head on a set.

    Each sample gives two images: x_c' (target M) and x_c (target empty).
    """
    net = load_vqvae(ckpt).eval()
    state = load_checkpoint(ckpt)["state_dict"]
    if "mask_head.0.weight" not in state:
        raise ValueError(f"{ckpt}: no mask_head weights (not a MaskHeadBlindTask checkpoint)")
    w = state["mask_head.0.weight"]
    head = nn.Sequential(
        nn.Conv2d(w.shape[1], w.shape[0], 3, padding=1), nn.ReLU(), nn.Conv2d(w.shape[0], 1, 1)
    )
    head.load_state_dict({k[10:]: v for k, v in state.items() if k.startswith("mask_head.")})
    probs, targets = [], []
    for it in _overlay_set(overlay_set):
        for x, m in ((it["overlay"], it["overlay_mask"]), (it["image"], None)):
            h = net.enc_b(x[None])
            probs.append(torch.sigmoid(head(h)))
            cover = (
                torch.zeros_like(probs[-1])
                if m is None
                else F.adaptive_avg_pool2d(m[None].float(), h.shape[-2:])
            )
            targets.append(cover)
    return detection_figures(torch.cat(probs), torch.cat(targets))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="what", required=True)
    s = sub.add_parser("score-mask-given", help="score a MaskGivenBlindTask checkpoint")
    s.add_argument("--ckpt", required=True)
    s.add_argument("--baseline-ckpt", required=True)
    s.add_argument("--overlay-set", required=True)
    d = sub.add_parser("detect", help="how well a MaskHeadBlindTask's head finds M")
    d.add_argument("--ckpt", required=True)
    d.add_argument("--overlay-set", required=True)
    args = p.parse_args(argv)
    if args.what == "score-mask-given":
        res: dict[str, Any] = score_mask_given(args.ckpt, args.baseline_ckpt, args.overlay_set)
    else:
        res = detection_scores(args.ckpt, args.overlay_set)
    print(json.dumps({k: (round(v, 4) if isinstance(v, float) else v) for k, v in res.items()}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
