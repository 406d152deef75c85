"""Vector quantiser with an exponential-moving-average codebook (VQ-VAE, van den Oord 2017).

The EMA update replaces the codebook term of eq. (1) of the paper; the commitment term
``beta * ||sg[e] - E(x)||^2`` remains a loss. The search and the statistics are lean: one
``addmm`` for the distances, ``argmin``, ``bincount`` and ``index_add_`` for the EMA sums, no
dense ``N x K`` one-hot.
"""

from __future__ import annotations

import math
from typing import Any, Literal, NamedTuple

import torch
import torch.distributed as dist
import torch.nn.functional as F
from torch import Tensor, nn

__all__ = ["QuantizerOutput", "VectorQuantizerEMA"]


class QuantizerOutput(NamedTuple):
    """What :class:`VectorQuantizerEMA` returns.

    Attributes:
        quantized: ``(B, D, H, W)`` codebook vectors with the straight-through gradient.
        indices: ``(B, H, W)`` code indices.
        commitment: scalar ``beta * ||sg[e] - z||^2`` (the second term of eq. 1).
        perplexity: scalar, ``exp`` of the entropy of code use in this batch.
        usage: scalar fraction of codes used at least once in this batch.
        dead_codes: scalar number of codes whose EMA cluster size is below the threshold.
    """

    quantized: Tensor
    indices: Tensor
    commitment: Tensor
    perplexity: Tensor
    usage: Tensor
    dead_codes: Tensor


# Distances held at once by the nearest-code search (elements, 8 MiB in fp32).
_SEARCH_CHUNK = 1 << 21
# Rows the k-means initialisation works on; a larger first batch is subsampled, without
# replacement, to this many.
_KMEANS_MAX_ROWS = 20_000
# Noise, relative to the spread of the data, that separates the codes seeded on duplicate
# rows when the first batch holds fewer distinct vectors than codes.
_DUPLICATE_JITTER = 1e-3


def _world_size() -> int:
    return dist.get_world_size() if dist.is_available() and dist.is_initialized() else 1


def _rank() -> int:
    return dist.get_rank() if dist.is_available() and dist.is_initialized() else 0


def _nearest_rows(flat: Tensor, codes: Tensor) -> Tensor:
    """Index of the nearest row of ``codes`` (``(K, D)``) for each row of ``flat`` (``(N, D)``).

    The ``(N, K)`` distances are formed ``_SEARCH_CHUNK`` elements at a time.
    """
    e_sq = (codes * codes).sum(1)  # ||z||^2 is constant per row and does not change the argmin
    rows = max(1, _SEARCH_CHUNK // codes.shape[0])
    if flat.shape[0] <= rows:
        return torch.addmm(e_sq, flat, codes.t(), alpha=-2.0).min(1).indices
    out = torch.empty(flat.shape[0], dtype=torch.long, device=flat.device)
    for start in range(0, flat.shape[0], rows):
        part = flat[start : start + rows]
        # min() measured faster than argmin() on CPU
        out[start : start + rows] = torch.addmm(e_sq, part, codes.t(), alpha=-2.0).min(1).indices
    return out


def _kmeans_pp_seeds(x: Tensor, k: int, gen: torch.Generator) -> Tensor:
    """k-means++ seeding (Arthur and Vassilvitskii 2007): ``k`` rows of ``x`` (``(N, D)``).

    The first row is drawn uniformly, each next one with probability proportional to its
    squared distance to the nearest row drawn so far (D^2 sampling). Drawn rows, and rows equal
    to them, are at distance 0, so no row is drawn twice. When no row is left at a positive
    distance (``x`` holds fewer than ``k`` distinct rows), the remaining codes are undrawn rows,
    uniformly (any rows once all are drawn), plus noise of ``_DUPLICATE_JITTER`` times the
    spread of ``x``; the dead-code restarts move them later. Each draw is an exponential race
    (the argmin of ``Exp(1) / D^2``), so the loop never waits on the device.

    Args:
        x: ``(N, D)`` fp32 rows, ``N >= 1``.
        k: number of seeds.
        gen: the generator of every random draw, on ``x``'s device.

    Returns:
        ``(k, D)`` seeds, finite for finite ``x``.
    """
    n = x.shape[0]
    best = torch.ones(n, dtype=x.dtype, device=x.device)  # uniform weights for the first draw
    taken = torch.zeros(n, dtype=x.dtype, device=x.device)
    picks = torch.empty(k, dtype=torch.long, device=x.device)
    spare = torch.empty(k, dtype=torch.bool, device=x.device)
    for j in range(k):
        race = torch.empty(n, dtype=x.dtype, device=x.device).exponential_(generator=gen)
        # P(argmin race_i / w_i = i) = w_i / sum(w): D^2 sampling; w = 0 never wins.
        key = torch.where(best > 0, race / best, math.inf)
        low, pick = key.min(0)
        # The fallback: 1 - exp(-race) is uniform on [0, 1), so an undrawn row wins uniformly.
        fallback = (taken - torch.expm1(-race)).argmin()
        none_left = torch.isinf(low)
        pick = torch.where(none_left, fallback, pick)
        picks[j] = pick
        spare[j] = none_left
        dist_sq = (x - x.index_select(0, pick.view(1))).pow(2).sum(1)
        best = dist_sq if j == 0 else torch.minimum(best, dist_sq)
        taken.index_fill_(0, pick.view(1), 1.0)
    seeds = x.index_select(0, picks)
    spread = (x - x.mean(0)).pow(2).mean().sqrt()
    scale = torch.where(spread > 0, spread, x.pow(2).mean().sqrt())
    scale = torch.where(scale > 0, scale, torch.ones_like(scale))
    noise = torch.randn(seeds.shape, dtype=x.dtype, device=x.device, generator=gen)
    return seeds + noise * (_DUPLICATE_JITTER * scale) * spare.unsqueeze(1).to(x.dtype)


class VectorQuantizerEMA(nn.Module):
    """Nearest-code quantiser whose codebook follows an EMA of the encoder outputs.

    Args:
        num_codes: codebook size K.
        dim: code dimension D (the channel count of the input).
        decay: EMA decay of cluster sizes and sums.
        eps: Laplace smoothing of cluster sizes.
        beta: commitment weight of eq. (1).
        init: ``"kmeans"`` (k-means on the first training batch: k-means++ seeds, then
            ``kmeans_iters`` Lloyd steps), ``"sample"`` (distinct random encoder outputs of
            the first batch) or ``"random"`` (no data-dependent initialisation).
        kmeans_iters: Lloyd iterations of the k-means initialisation.
        dead_code_threshold: a code whose EMA cluster size (an EMA of how many vectors pick
            it per batch) falls below this is dead; dead codes are restarted from current
            encoder outputs when ``restart_dead`` is true. The default 1.0 ("picked less than
            once per batch") kept a tiny top codebook from collapsing to one code in tests,
            where 1e-3 let it collapse for hundreds of steps.
        restart_dead: restart dead codes during EMA updates.

    The k-means initialisation works on at most ``_KMEANS_MAX_ROWS`` vectors of the first
    batch (a random subset, drawn without replacement, of a larger one). Its seeds come from
    k-means++ (D^2 sampling without replacement), so well-separated clusters each get a code;
    when the batch holds fewer distinct vectors than codes, the codes left over are copies of
    its vectors plus a little noise, and the dead-code restarts move them later. Every random
    draw of the initialisation comes from a ``torch.Generator`` seeded by one draw from torch's
    global CPU generator, so ``torch.manual_seed`` (``seed_everything``) makes it reproducible.

    The codebook is held in fp32 and the search, the initialisation and the EMA statistics run
    in fp32 with autocast disabled, so ``bf16-mixed`` training does not corrupt them. Under DDP
    the per-batch counts and sums are all-reduced, and initialisation (computed on rank 0) and
    restarts are broadcast from rank 0, so every rank holds the same codebook.
    """

    embedding: Tensor
    cluster_size: Tensor
    embed_sum: Tensor
    initialized: Tensor

    def __init__(
        self,
        num_codes: int = 512,
        dim: int = 64,
        decay: float = 0.99,
        eps: float = 1e-5,
        beta: float = 0.25,
        init: Literal["kmeans", "sample", "random"] = "kmeans",
        kmeans_iters: int = 10,
        dead_code_threshold: float = 1.0,
        restart_dead: bool = True,
    ) -> None:
        super().__init__()
        if num_codes < 1 or dim < 1:
            raise ValueError(f"num_codes and dim must be positive, got {num_codes}, {dim}")
        if not 0.0 < decay < 1.0:
            raise ValueError(f"decay must be in (0, 1), got {decay}")
        self.num_codes, self.dim = num_codes, dim
        self.decay, self.eps, self.beta = decay, eps, beta
        self.init, self.kmeans_iters = init, kmeans_iters
        self.dead_code_threshold, self.restart_dead = dead_code_threshold, restart_dead
        embed = torch.randn(num_codes, dim) / dim**0.5
        self.register_buffer("embedding", embed)
        # Non-zero initial cluster sizes: with zeros, an unused code's embedding becomes
        # embed_sum / eps after one update and explodes.
        self.register_buffer("cluster_size", torch.ones(num_codes))
        self.register_buffer("embed_sum", embed.clone())
        self.register_buffer("initialized", torch.tensor(init == "random"))
        self._init_cache: bool | None = None

    def extra_repr(self) -> str:
        return f"num_codes={self.num_codes}, dim={self.dim}, decay={self.decay}, init={self.init}"

    def forward(
        self, z: Tensor, update: bool | None = None, update_mask: Tensor | None = None
    ) -> QuantizerOutput:
        """Quantise ``z`` and, in training, update the codebook.

        Args:
            z: ``(B, D, H, W)`` encoder output.
            update: update the EMA codebook; ``None`` means "when training".
            update_mask: optional ``(B,)`` boolean; only these samples feed the EMA update and
                the dead-code restarts (e.g. the clean arm of a Siamese batch).

        Returns:
            A :class:`QuantizerOutput`.
        """
        if z.ndim != 4 or z.shape[1] != self.dim:
            raise ValueError(f"expected (B, {self.dim}, H, W), got {tuple(z.shape)}")
        do_update = self.training if update is None else update
        with torch.autocast(device_type=z.device.type, enabled=False):
            zf = z.float()
            b, d, h, w = zf.shape
            flat = zf.permute(0, 2, 3, 1).reshape(-1, d)
            # Per-row 0/1 weights rather than boolean indexing: no host sync on the hot path.
            weight = None
            if update_mask is not None:
                weight = update_mask.to(flat.dtype).repeat_interleave(h * w)
            if do_update and not self._is_initialized():
                sel = flat if weight is None else flat[weight > 0]
                self._data_init(sel.detach())
            indices = self.nearest(flat)
            quant = F.embedding(indices, self.embedding)  # a buffer: no gradient
            counts = torch.bincount(indices, minlength=self.num_codes).to(flat.dtype)
            if do_update:
                self._ema_update(flat.detach(), indices, weight, counts if weight is None else None)
            diff = quant - flat
            commitment = self.beta * diff.pow(2).mean()
            quant_st = flat + diff.detach()
            probs = counts / counts.sum().clamp_min(1.0)
            perplexity = torch.exp(-(probs * torch.log(probs + 1e-10)).sum())
            usage = (counts > 0).float().mean()
            dead = (self.cluster_size < self.dead_code_threshold).sum()
        quantized = quant_st.view(b, h, w, d).permute(0, 3, 1, 2)
        return QuantizerOutput(
            quantized, indices.view(b, h, w), commitment, perplexity, usage, dead
        )

    def _is_initialized(self) -> bool:
        # Cached on the host so a GPU step does not sync on the buffer; reset on state load.
        if self._init_cache is None:
            self._init_cache = bool(self.initialized)
        return self._init_cache

    def _load_from_state_dict(self, *args: Any, **kwargs: Any) -> None:
        self._init_cache = None
        super()._load_from_state_dict(*args, **kwargs)

    @torch.no_grad()
    def nearest(self, flat: Tensor) -> Tensor:
        """Index of the nearest code for each row of ``flat`` (``(N, D)``).

        The ``(N, K)`` distances are formed ``_SEARCH_CHUNK`` elements at a time: a whole
        matrix (67 MB for a Siamese batch of 32 at 128 px) is a fresh allocation every step,
        whose page faults and cache misses made the search grow faster than ``N``. They are
        computed in fp32 with autocast disabled, also when called under ``torch.autocast``
        (where ``addmm`` would otherwise run in bf16 and pick other codes).
        """
        with torch.autocast(device_type=flat.device.type, enabled=False):
            return _nearest_rows(flat.float(), self.embedding)

    def lookup(self, indices: Tensor) -> Tensor:
        """Codebook vectors for ``(B, H, W)`` indices, as ``(B, D, H, W)``."""
        return F.embedding(indices, self.embedding).permute(0, 3, 1, 2).contiguous()

    @torch.no_grad()
    def _ema_update(
        self,
        flat: Tensor,
        indices: Tensor,
        weight: Tensor | None = None,
        counts: Tensor | None = None,
    ) -> None:
        if counts is None:
            counts = torch.bincount(indices, weights=weight, minlength=self.num_codes)
            counts = counts.to(flat.dtype)
        sums = self._code_sums(flat, indices, weight)
        if _world_size() > 1:
            dist.all_reduce(counts)
            dist.all_reduce(sums)
        self.cluster_size.mul_(self.decay).add_(counts, alpha=1 - self.decay)
        self.embed_sum.mul_(self.decay).add_(sums, alpha=1 - self.decay)
        n = self.cluster_size.sum()
        smoothed = (self.cluster_size + self.eps) / (n + self.num_codes * self.eps) * n
        self.embedding.copy_(self.embed_sum / smoothed.unsqueeze(1))
        if self.restart_dead:
            self._restart_dead(flat, weight)

    def _code_sums(self, flat: Tensor, indices: Tensor, weight: Tensor | None) -> Tensor:
        """``(K, D)`` sums of the (weighted) vectors assigned to each code.

        ``index_add_`` on accelerators (atomic adds); on the CPU a sparse ``(K, N) @ (N, D)``
        product, which measured about twice as fast as ``index_add_`` for 65k x 64 inputs.
        """
        if flat.device.type != "cpu":
            src = flat if weight is None else flat * weight[:, None]
            return torch.zeros_like(self.embed_sum).index_add_(0, indices, src)
        n = flat.shape[0]
        values = weight if weight is not None else flat.new_ones(n)
        rows = torch.stack([indices, torch.arange(n, device=flat.device)])
        assign = torch.sparse_coo_tensor(
            rows, values, (self.num_codes, n), is_coalesced=False, check_invariants=False
        )
        return torch.sparse.mm(assign, flat)

    @torch.no_grad()
    def _restart_dead(self, flat: Tensor, weight: Tensor | None = None) -> None:
        """Replace dead codes by random current encoder outputs, without a host sync.

        Candidates are rows with a positive ``weight`` (all rows when ``None``).
        """
        if flat.shape[0] == 0:
            return
        dead = (self.cluster_size < self.dead_code_threshold).unsqueeze(1)
        if weight is None:
            pick = torch.randint(0, flat.shape[0], (self.num_codes,), device=flat.device)
        else:  # an all-zero weight falls back to uniform picks (multinomial needs mass)
            p = weight + (weight.sum() <= 0).to(weight.dtype)
            pick = torch.multinomial(p, self.num_codes, replacement=True)
        fresh = flat[pick]
        if _world_size() > 1:
            dist.broadcast(fresh, 0)
        self.embedding.copy_(torch.where(dead, fresh, self.embedding))
        self.embed_sum.copy_(torch.where(dead, fresh, self.embed_sum))
        self.cluster_size.copy_(torch.where(dead.squeeze(1), 1.0, self.cluster_size))

    @torch.no_grad()
    def _data_init(self, flat: Tensor) -> None:
        """Initialise the codebook from ``flat`` (``(N, D)`` fp32) on rank 0; broadcast it.

        With no rows on rank 0 nothing happens on any rank, and the next training batch tries
        again. Every rank makes the same single draw from the global CPU generator.
        """
        if self.init in ("sample", "kmeans"):
            world = _world_size()
            rows = flat.shape[0]
            if world > 1:  # rank 0's rows decide, so that all ranks join the same broadcasts
                count = torch.tensor([rows], device=self.embedding.device)
                dist.broadcast(count, 0)
                rows = int(count.item())
            if rows == 0:
                return
            seed = int(torch.randint(0, 2**62, (1,)).item())
            if _rank() == 0:
                gen = torch.Generator(device=flat.device).manual_seed(seed)
                embed = self._init_codes(flat.float(), gen)
            else:
                embed = torch.empty_like(self.embedding)
            if world > 1:
                dist.broadcast(embed, 0)
            self.embedding.copy_(embed)
            self.embed_sum.copy_(embed)
            self.cluster_size.fill_(1.0)
        self.initialized.fill_(True)
        self._init_cache = True

    def _init_codes(self, flat: Tensor, gen: torch.Generator) -> Tensor:
        """``(K, D)`` initial codes from ``flat`` (``(N, D)``, ``N >= 1``) for ``self.init``."""
        n, k = flat.shape[0], self.num_codes
        if self.init == "sample":  # distinct rows while there are enough of them
            if n >= k:
                pick = torch.randperm(n, generator=gen, device=flat.device)[:k]
            else:
                pick = torch.randint(0, n, (k,), generator=gen, device=flat.device)
            return flat[pick].clone()
        if n > _KMEANS_MAX_ROWS:
            keep = torch.randperm(n, generator=gen, device=flat.device)[:_KMEANS_MAX_ROWS]
            flat = flat[keep]
        embed = _kmeans_pp_seeds(flat, k, gen)
        for _ in range(self.kmeans_iters):  # Lloyd; a code left without rows stays put
            idx = _nearest_rows(flat, embed)
            cnt = torch.bincount(idx, minlength=k).to(flat.dtype)
            sums = torch.zeros_like(embed).index_add_(0, idx, flat)
            mean = sums / cnt.clamp_min(1.0).unsqueeze(1)
            embed = torch.where((cnt > 0).unsqueeze(1), mean, embed)
        return embed
