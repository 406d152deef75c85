"""Codebook health over an evaluation set: perplexity, usage, dead codes.

Code use is counted over every encoded image of the set (not per batch, as the training
logs do), separately for the clean images ``x_c`` and the overlaid ones ``x_c'``:

* ``perplexity``: ``exp`` of the entropy of the code histogram (clean and overlaid pooled);
  ``num_codes`` when every code is used equally, 1 when one code does everything;
* ``usage``: the fraction of codes used at least once; ``unused_codes`` the others;
* ``dead_codes_ema``: codes whose EMA cluster size in the checkpoint is under the
  quantiser's ``dead_code_threshold`` (what training would restart);
* ``codes_only_in_overlay``: codes that some ``x_c'`` uses and no ``x_c`` does. A blind
  encoder has no reason to use a code only for images with the object, so a large number
  here is leakage in the code book itself.
"""

from __future__ import annotations

import torch
from torch import Tensor

from blindkit.evaluation.leakage import LEVELS
from blindkit.models.quantizer import VectorQuantizerEMA
from blindkit.models.vqvae2 import VQVAE2, VQVAE2Encoding

__all__ = ["CodebookCounter", "perplexity"]


def perplexity(counts: Tensor) -> float:
    """``exp(H)`` of a code histogram; 0 for an empty histogram."""
    total = counts.sum()
    if float(total) <= 0:
        return 0.0
    p = counts.double() / total
    nz = p[p > 0]
    return float(torch.exp(-(nz * nz.log()).sum()))


class CodebookCounter:
    """Histograms of code use of one :class:`VQVAE2`, for clean and overlaid images.

    Args:
        net: the network whose quantisers are counted.
    """

    def __init__(self, net: VQVAE2) -> None:
        self.quantizers: dict[str, VectorQuantizerEMA] = {
            "top": net.quantize_t,
            "bottom": net.quantize_b,
        }
        self.counts = {
            arm: {
                lv: torch.zeros(q.num_codes, dtype=torch.long) for lv, q in self.quantizers.items()
            }
            for arm in ("clean", "overlay")
        }

    def update(self, clean: VQVAE2Encoding, overlay: VQVAE2Encoding) -> None:
        """Count the codes of one batch of ``x_c`` and ``x_c'`` encodings."""
        for arm, enc in (("clean", clean), ("overlay", overlay)):
            for lv, idx in (("top", enc.indices_top), ("bottom", enc.indices_bottom)):
                n = self.quantizers[lv].num_codes
                self.counts[arm][lv] += torch.bincount(idx.flatten().cpu(), minlength=n)

    def summary(self) -> dict[str, dict[str, float | int]]:
        """Figures per level.

        Returns:
            ``{level: {"num_codes", "perplexity", "usage", "unused_codes", "dead_codes_ema",
            "codes_only_in_overlay"}}``.
        """
        out: dict[str, dict[str, float | int]] = {}
        for lv in LEVELS:
            q = self.quantizers[lv]
            clean, over = self.counts["clean"][lv], self.counts["overlay"][lv]
            both = clean + over
            used = both > 0
            dead = int((q.cluster_size.detach().cpu() < q.dead_code_threshold).sum())
            out[lv] = {
                "num_codes": q.num_codes,
                "perplexity": perplexity(both),
                "usage": float(used.float().mean()),
                "unused_codes": int((~used).sum()),
                "dead_codes_ema": dead,
                "codes_only_in_overlay": int(((over > 0) & (clean == 0)).sum()),
            }
        return out
