"""The overlay function O(z_c, z_c', M) of §III-B, batched on the device.

For each background x_c the :class:`Overlay` module picks ``k`` cut-outs from a bank, warps
each with its own random affine transform (scale relative to the background, rotation,
translation, horizontal flip), optionally jitters its colours and feathers its edge, and
alpha-composites it::

    x_c' = x_c * (1 - M) + o * M

Only each object's destination box is warped and blended ("crop and paste"), not the whole
canvas: the boxes are planned on the host from the drawn parameters (the extent of the warped
cut-out canvas, clipped to the image), objects of one slot are grouped by box size, and each
group is warped by **one** ``grid_sample`` call on padded crops of the group's largest box,
then blended into the canvas: on a CPU through one strided view per crop, updated by
``torch._foreach_*`` calls (one dispatch per group), on an accelerator by one flat gather and
one scatter of the crops. Colour and alpha
travel through the same call (premultiplied), so image and mask get exactly the same
transform. The output equals warping and blending whole canvases (checked to 1/255 in
``tests/data/test_overlay_crop.py``) at a fraction of the work. The module is pure tensor
code: the same forward runs on CPU and GPU, with random parameters drawn from a CPU
:class:`torch.Generator` so a seed gives the same overlays on either device, and every call
draws new ones.

Example:
    >>> import torch
    >>> ov = Overlay(k_min=1, k_max=2, seed=0)
    >>> bank_rgb, bank_mask = torch.rand(5, 3, 32, 32), torch.ones(5, 1, 32, 32)
    >>> out = ov(torch.rand(4, 3, 64, 64), bank_rgb, bank_mask)
    >>> out.overlay.shape, out.mask.shape, out.boxes.shape
    (torch.Size([4, 3, 64, 64]), torch.Size([4, 1, 64, 64]), torch.Size([4, 2, 4]))
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import torch
import torch.nn.functional as F
from kornia.enhance import adjust_hue, adjust_saturation
from kornia.filters import gaussian_blur2d
from torch import Tensor, nn

from blindkit.data.overlay_blend import DevicePlan, GroupSpec, blend_crops, first_last
from blindkit.data.overlay_plan import affine_matrices, crop_grid, mask_boxes, plan_crops

__all__ = ["Overlay", "OverlayOutput", "OverlayParams", "affine_matrices", "mask_boxes"]


@dataclass
class OverlayParams:
    """The random draw of one :class:`Overlay` call; every tensor is ``(B, K)`` on the CPU.

    Attributes:
        index: bank index of each pasted object, ``-1`` for empty slots.
        scale: the object's longer side as a fraction of the background's shorter side.
        angle: rotation in degrees.
        center: ``(B, K, 2)`` object centre in background pixels (x, y).
        flip: whether the object is mirrored left-right.
        jitter: ``(B, K, 4)`` brightness, contrast, saturation factors and hue shift (turns).
    """

    index: Tensor
    scale: Tensor
    angle: Tensor
    center: Tensor
    flip: Tensor
    jitter: Tensor

    def record(self, b: int) -> list[dict[str, float | int | bool | list[float]]]:
        """JSON-able per-object parameters of background ``b`` (for evaluation manifests)."""
        out: list[dict[str, float | int | bool | list[float]]] = []
        for j in range(self.index.shape[1]):
            if int(self.index[b, j]) < 0:
                continue
            out.append(
                {
                    "bank_index": int(self.index[b, j]),
                    "scale": round(float(self.scale[b, j]), 6),
                    "angle": round(float(self.angle[b, j]), 4),
                    "center": [round(float(v), 3) for v in self.center[b, j]],
                    "flip": bool(self.flip[b, j]),
                    "jitter": [round(float(v), 5) for v in self.jitter[b, j]],
                }
            )
        return out


@dataclass
class OverlayOutput:
    """What :class:`Overlay` returns.

    Attributes:
        overlay: ``(B, 3, H, W)`` x_c'.
        mask: ``(B, 1, H, W)`` binary M: 1 wherever any pasted object contributes, so x_c' equals
            x_c exactly where it is 0.
        soft_mask: ``(B, 1, H, W)`` the compositing weight in ``[0, 1]`` (anti-aliased and, with
            ``feather > 0``, feathered edges); ``x_c' = x_c (1 - soft) + o soft`` overall.
        boxes: ``(B, K, 4)`` per-object boxes ``x0, y0, x1, y1`` in pixels (exclusive max) of
            each object's pasted extent, ``-1`` rows for empty slots or objects off the image.
        params: the random draw, for provenance records.
    """

    overlay: Tensor
    mask: Tensor
    soft_mask: Tensor
    boxes: Tensor
    params: OverlayParams


class Overlay(nn.Module):
    """Paste ``k`` random cut-outs into every background of a batch (§III-B).

    Args:
        k_min: fewest objects per background (>= 0).
        k_max: most objects per background (>= ``k_min``, >= 1).
        scale: range of the object's longer side as a fraction of the background's shorter
            side (the bank's canvases fit their object tightly).
        rotation: rotations are drawn uniformly in ``[-rotation, rotation]`` degrees.
        translate: object centres are drawn uniformly over the central ``translate``
            fraction of the image (1.0: anywhere).
        flip: probability of mirroring an object left-right.
        brightness: multiplicative brightness factor drawn in ``[1 - b, 1 + b]``.
        contrast: contrast factor (about the object's mean grey) in ``[1 - c, 1 + c]``.
        saturation: saturation factor in ``[1 - s, 1 + s]``.
        hue: hue shift in ``[-hue, hue]`` turns (<= 0.5).
        feather: Gaussian sigma in pixels of a feathered, inward-fading mask edge (0: off).
        binary_threshold: M = soft mask > this (0.0: every pixel an object touches).
        seed: seed of the module's own CPU generator; ``None`` draws from torch's global RNG
            (which ``seed_everything`` seeds).
    """

    #: Blend through crop views on a CPU (``False``: the accelerators' flat scatter everywhere,
    #: which the tests use to check both paths on a CPU).
    _cpu_views: ClassVar[bool] = True

    def __init__(
        self,
        k_min: int = 1,
        k_max: int = 2,
        scale: tuple[float, float] = (0.25, 0.6),
        rotation: float = 15.0,
        translate: float = 0.8,
        flip: float = 0.5,
        brightness: float = 0.0,
        contrast: float = 0.0,
        saturation: float = 0.0,
        hue: float = 0.0,
        feather: float = 0.0,
        binary_threshold: float = 0.0,
        seed: int | None = None,
    ) -> None:
        super().__init__()
        if k_min < 0 or k_max < max(k_min, 1):
            raise ValueError(f"need 0 <= k_min <= k_max and k_max >= 1, got {k_min}, {k_max}")
        if not 0 < scale[0] <= scale[1]:
            raise ValueError(f"scale must be 0 < min <= max, got {tuple(scale)}")
        for name, v, hi in (
            ("translate", translate, 1.0),
            ("flip", flip, 1.0),
            ("brightness", brightness, 1.0),
            ("contrast", contrast, 1.0),
            ("saturation", saturation, 1.0),
            ("hue", hue, 0.5),
        ):
            if not 0.0 <= v <= hi:
                raise ValueError(f"{name} must be in [0, {hi}], got {v}")
        if feather < 0 or rotation < 0 or not 0 <= binary_threshold < 1:
            raise ValueError("feather and rotation must be >= 0, binary_threshold in [0, 1)")
        self.k_min, self.k_max = k_min, k_max
        self.scale = (float(scale[0]), float(scale[1]))
        self.rotation, self.translate, self.flip = rotation, translate, flip
        self.jitter = (brightness, contrast, saturation, hue)
        self.feather, self.binary_threshold = feather, binary_threshold
        self.generator: torch.Generator | None = None
        if seed is not None:
            self.reseed(seed)

    def with_objects(self, k_min: int, k_max: int) -> Overlay:
        """A new module with the same parameters but ``k_min`` to ``k_max`` objects each.

        The new module has no generator of its own (pass ``generator=`` when calling it).
        """
        b, c, s, h = self.jitter
        return Overlay(
            k_min=k_min,
            k_max=k_max,
            scale=self.scale,
            rotation=self.rotation,
            translate=self.translate,
            flip=self.flip,
            brightness=b,
            contrast=c,
            saturation=s,
            hue=h,
            feather=self.feather,
            binary_threshold=self.binary_threshold,
        )

    def reseed(self, seed: int) -> None:
        """Restart the module's random stream at ``seed``."""
        self.generator = torch.Generator().manual_seed(int(seed))

    def extra_repr(self) -> str:
        return (
            f"k=[{self.k_min}, {self.k_max}], scale={self.scale}, rotation={self.rotation}, "
            f"translate={self.translate}, flip={self.flip}, jitter={self.jitter}, "
            f"feather={self.feather}"
        )

    def sample(
        self, b: int, n_bank: int, size: tuple[int, int], generator: torch.Generator | None = None
    ) -> OverlayParams:
        """Draw the parameters of one call for ``b`` backgrounds of ``size`` = (H, W)."""
        g = generator if generator is not None else self.generator
        return self.params_from(*self.draw(b, n_bank, g), size)

    def draw(
        self, b: int, n_bank: int, generator: torch.Generator | None
    ) -> tuple[Tensor, Tensor, Tensor]:
        """The raw draw of :meth:`sample`: uniforms ``(b, K, 10)``, counts ``(b,)``, bank indices."""
        kk, g = self.k_max, generator
        u = torch.rand(b, kk, 10, generator=g, dtype=torch.float64)
        k = torch.randint(self.k_min, self.k_max + 1, (b,), generator=g)
        return u, k, torch.randint(0, n_bank, (b, kk), generator=g)

    def params_from(
        self, u: Tensor, k: Tensor, index: Tensor, size: tuple[int, int]
    ) -> OverlayParams:
        """The parameters of a raw draw (:meth:`draw`) for backgrounds of ``size`` = (H, W)."""
        kk, (h, w) = self.k_max, size
        index = torch.where(torch.arange(kk).unsqueeze(0) < k.unsqueeze(1), index, -1)
        lo, hi = self.scale
        scale = lo + (hi - lo) * u[..., 0]
        angle = (2 * u[..., 1] - 1) * self.rotation
        t = self.translate
        center = torch.stack(
            [((1 - t) / 2 + t * u[..., 2]) * (w - 1), ((1 - t) / 2 + t * u[..., 3]) * (h - 1)],
            dim=-1,
        )
        flip = u[..., 4] < self.flip
        br, co, sa, hu = self.jitter
        jitter = torch.stack(
            [
                1 + br * (2 * u[..., 5] - 1),
                1 + co * (2 * u[..., 6] - 1),
                1 + sa * (2 * u[..., 7] - 1),
                hu * (2 * u[..., 8] - 1),
            ],
            dim=-1,
        )
        return OverlayParams(
            index, scale.float(), angle.float(), center.float(), flip, jitter.float()
        )

    def _colour(self, rgb: Tensor, alpha: Tensor, factors: Tensor) -> Tensor:
        br, co, sa, hu = self.jitter
        if br > 0:
            rgb = rgb * factors[:, 0].view(-1, 1, 1, 1)
        if co > 0:
            grey = rgb.mean(1, keepdim=True)
            mean = (grey * alpha).sum((2, 3), keepdim=True) / alpha.sum(
                (2, 3), keepdim=True
            ).clamp_min(1e-6)
            rgb = (rgb - mean) * factors[:, 1].view(-1, 1, 1, 1) + mean
        rgb = rgb.clamp(0, 1)
        if sa > 0:
            rgb = adjust_saturation(rgb, factors[:, 2])
        if hu > 0:
            rgb = adjust_hue(rgb, factors[:, 3] * 2 * math.pi)
        return rgb.clamp(0, 1)

    def _sources(self, rgb: Tensor, alpha: Tensor, jitter: Tensor, dt: torch.dtype) -> Tensor:
        """``(n, 4, h, w)`` premultiplied colour and alpha of the picked cut-outs, in ``dt``."""
        if rgb.dtype == alpha.dtype:  # one conversion for both
            src = torch.cat([rgb, alpha], 1).to(dt)
            if rgb.dtype == torch.uint8:
                src = src.mul_(1.0 / 255.0)
        else:
            src = torch.cat(
                [t.to(dt) / 255.0 if t.dtype == torch.uint8 else t.to(dt) for t in (rgb, alpha)],
                1,
            )
        if any(v > 0 for v in self.jitter):
            rgb = self._colour(src[:, :3], src[:, 3:], jitter.to(src.device, dt))
            return torch.cat([rgb * src[:, 3:], src[:, 3:]], 1)
        src[:, :3] *= src[:, 3:]
        return src

    def _paste(
        self, canvases: tuple[Tensor, ...], src: Tensor, plan: DevicePlan, group: GroupSpec
    ) -> None:
        """Warp one group of objects into crops and blend them into the canvases in place.

        ``canvases`` are ``(out, soft_mask, mask, rows_on, cols_on)``: the last two collect,
        per listed object, which crop rows and columns it covers (for its box).
        """
        out, _, _, rows_on, cols_on = canvases
        s0, s1, sh, sw, _ = group
        dt = out.dtype
        grid = crop_grid(plan.coeffs[s0:s1], sh, sw)
        warped = F.grid_sample(
            src[s0:s1], grid, mode="bilinear", padding_mode="zeros", align_corners=True
        )
        premult, a = warped[:, :3], warped[:, 3:]
        on = a > self.binary_threshold  # where each object contributes
        soft = a
        if self.feather > 0:  # the crop holds the whole support: its zero padding is exact
            ks = 2 * math.ceil(3 * self.feather) + 1
            blurred = gaussian_blur2d(a, (ks, ks), (self.feather, self.feather), "constant")
            soft = torch.minimum(a, blurred)  # fades inward, never grows past the object
        if self.binary_threshold > 0:
            soft = soft * on
        if soft is not a:  # composite o * soft with o = premult / a (un-premultiplied colour)
            premult = premult * (soft / a.clamp_min(1e-6))
        views = out.device.type == "cpu" and Overlay._cpu_views
        blend_crops(canvases[:3], premult, soft, on.to(dt), plan, group, views)
        # on = a > threshold, so a row (column) holds the object where its largest a does;
        # float max reductions are several times faster than boolean any() on a CPU.
        rows_on[s0:s1, :sh] = a[:, 0].amax(2) > self.binary_threshold
        cols_on[s0:s1, :sw] = a[:, 0].amax(1) > self.binary_threshold

    def forward(
        self,
        image: Tensor,
        cutouts: Tensor,
        cutout_masks: Tensor,
        generator: torch.Generator | None = None,
        params: OverlayParams | None = None,
    ) -> OverlayOutput:
        """Composite random cut-outs into ``image``.

        Args:
            image: ``(B, 3, H, W)`` backgrounds x_c in ``[0, 1]``.
            cutouts: ``(N, 3, h, w)`` bank of cut-out colours (float in ``[0, 1]`` or uint8),
                each object centred and tightly fitted in its canvas.
            cutout_masks: ``(N, 1, h, w)`` their alpha masks (float or uint8).
            generator: draw from this generator instead of the module's (e.g. a fixed seed
                per validation batch).
            params: paste these parameters (one row per background, drawn by :meth:`sample`
                for this bank and size) instead of drawing new ones.

        Returns:
            :class:`OverlayOutput` with x_c', binary and soft M, boxes and the parameters.
        """
        if image.ndim != 4 or image.shape[1] != 3:
            raise ValueError(f"image must be (B, 3, H, W), got {tuple(image.shape)}")
        n, _, ch, cw = cutouts.shape
        if n == 0:
            raise ValueError("the cut-out bank is empty: nothing to overlay")
        if cutout_masks.shape != (n, 1, ch, cw) or cutouts.shape[1] != 3:
            raise ValueError(
                f"cutouts must be (N, 3, h, w) and cutout_masks (N, 1, h, w); got "
                f"{tuple(cutouts.shape)} and {tuple(cutout_masks.shape)}"
            )
        b, _, h, w = image.shape
        dev, dt = image.device, image.dtype
        p = params if params is not None else self.sample(b, n, (h, w), generator)
        if p.index.shape != (b, self.k_max):
            raise ValueError(f"params hold {tuple(p.index.shape)} slots, not ({b}, {self.k_max})")
        valid = p.index >= 0
        out = image.clone(memory_format=torch.contiguous_format)  # crop views assume it
        soft_mask = torch.zeros(b, 1, h, w, device=dev, dtype=dt)
        mask = torch.zeros(b, 1, h, w, device=dev, dtype=dt)
        boxes = torch.full((b, self.k_max, 4), -1.0, device=dev, dtype=dt)
        zoom = p.scale[valid].double() * (min(h, w) / max(ch, cw))
        mats = affine_matrices(
            zoom, p.angle[valid].double(), p.center[valid].double(), p.flip[valid], (ch, cw)
        )
        plan = plan_crops(mats, valid, (ch, cw), (h, w))
        if not plan.groups:  # no object, or all off the image
            return OverlayOutput(out, mask, soft_mask, boxes, p)
        sel = p.index[valid][plan.order].to(dev, non_blocking=True)  # in the plan's order
        picked = cutouts.index_select(0, sel), cutout_masks.index_select(0, sel)
        src = self._sources(*picked, p.jitter[valid][plan.order], dt)
        ints = plan.ints.to(dev, non_blocking=True)
        chan = torch.arange(3, device=dev).view(1, 3, 1, 1) * (h * w)
        host = plan.ints[:, 4:6].tolist()
        dplan = DevicePlan(ints, plan.coeffs.to(dev, dt), chan, host)
        rows_on = torch.zeros(len(sel), h, dtype=torch.bool, device=dev)
        cols_on = torch.zeros(len(sel), w, dtype=torch.bool, device=dev)
        canvases = (out, soft_mask, mask, rows_on, cols_on)
        for group in plan.groups:
            self._paste(canvases, src, dplan, group)
        crop = first_last(rows_on, cols_on)  # (m, 4) in crop pixels, -1 if empty
        shift = ints[:, 2:4].repeat(1, 2).to(dt)
        boxes[ints[:, 0], ints[:, 1]] = torch.where(crop >= 0, crop + shift, crop)
        return OverlayOutput(out, mask, soft_mask, boxes, p)
