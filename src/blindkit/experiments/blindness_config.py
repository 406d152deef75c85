"""What ``blindkit experiment blindness`` compares: the blind variants, datasets and presets.

Each variant is a set of :class:`~blindkit.tasks.BlindTask` arguments merged over a dataset's
shipped recipe; each preset the sizes of one run, every field named.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

__all__ = ["DATASETS", "PRESETS", "VARIANTS", "BlindnessPreset"]

#: The blind variants the harness knows: name -> (what it is, ``model.init_args`` of the
#: ``BlindTask``). Each is merged over the dataset's recipe, so ``shipped`` is the recipe as
#: it ships and every other variant states all it changes.
VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    "paper": (
        "eq. (8) exactly: L1 on the quantised latent (eq. 5), L_o per mask pixel, omega 1 "
        "from step 0 (recipes/model/blind_paper.yaml)",
        {
            "latent_loss": "l1",
            "latent_space": "quantized",
            "overlay_area": "mask",
            "balance": "none",
            "omega": 1.0,
            "omega_warmup": 0.0,
            "omega_ramp": 0.0,
        },
    ),
    "paper_w005": (
        "eq. (8) with omega 0.05 (the non-collapsing end of the paper's form)",
        {
            "latent_loss": "l1",
            "latent_space": "quantized",
            "overlay_area": "mask",
            "balance": "none",
            "omega": 0.05,
            "omega_warmup": 0.0,
            "omega_ramp": 0.0,
        },
    ),
    "code": (
        "the paper's form but L_l as code agreement (x_c' pre-quantised onto the clean codes)",
        {
            "latent_loss": "code",
            "overlay_area": "mask",
            "balance": "none",
            "omega": 1.0,
            "omega_warmup": 0.0,
            "omega_ramp": 0.0,
        },
    ),
    "code_image": (
        "code agreement, and L_o per image pixel (the scale of L_r), omega 1 from step 0",
        {
            "latent_loss": "code",
            "overlay_area": "image",
            "balance": "none",
            "omega": 1.0,
            "omega_warmup": 0.0,
            "omega_ramp": 0.0,
        },
    ),
    "code_gradnorm": (
        "code agreement, L_S rescaled so its gradient at the shared layer is 0.3x L_VQ's",
        {
            "latent_loss": "code",
            "overlay_area": "mask",
            "balance": "gradnorm",
            "omega": 0.3,
            "omega_warmup": 0.0,
            "omega_ramp": 0.0,
        },
    ),
    "warmup_w1": (
        "code agreement, L_o per image pixel, omega 0 for the first 25 % of the steps, "
        "ramped to 1 over the next 25 %",
        {
            "latent_loss": "code",
            "overlay_area": "image",
            "balance": "none",
            "omega": 1.0,
            "omega_warmup": 0.25,
            "omega_ramp": 0.25,
        },
    ),
    "warmup_w03": (
        "the same with omega 0.3 (the shipped default until 2026-12-15; now 0.15)",
        {
            "latent_loss": "code",
            "overlay_area": "image",
            "balance": "none",
            "omega": 0.3,
            "omega_warmup": 0.25,
            "omega_ramp": 0.25,
        },
    ),
    "warmup_w015": (
        "the same with omega 0.15 (the shipped default since 2026-12-15)",
        {
            "latent_loss": "code",
            "overlay_area": "image",
            "balance": "none",
            "omega": 0.15,
            "omega_warmup": 0.25,
            "omega_ramp": 0.25,
        },
    ),
    "warmup_w03_o3": (
        "warmup_w03 with gamma_o 3: D(e_c') against x_c weighted 0.9, near L_r's weight 1",
        {
            "latent_loss": "code",
            "overlay_area": "image",
            "balance": "none",
            "omega": 0.3,
            "gamma_o": 3.0,
            "omega_warmup": 0.25,
            "omega_ramp": 0.25,
        },
    ),
    "shipped": ("the recipe's model as shipped", {}),
}

#: Datasets: name -> (base recipe, held-out evaluation sets).
DATASETS: dict[str, tuple[str, tuple[str, ...]]] = {
    "carpark": ("quickstart", ("rendered", "pasted")),
    "coco_person": ("coco_person_blind", ("pasted",)),
    "coco_car": ("coco_car_blind", ("pasted",)),
}


@dataclass(frozen=True)
class BlindnessPreset:
    """Sizes of one harness run (every field named: read it in a diff).

    Args:
        name: the preset's name.
        steps: optimiser steps of every training (baseline and variants alike).
        image_size: side of the images in pixels.
        batch_size: backgrounds per step.
        net: ``VQVAE2`` arguments (empty: the recipe's network).
        carpark_pairs: rendered Siamese training pairs of the car park.
        carpark_eval_pairs: held-out rendered pairs (another seed).
        carpark_floors: storeys of the rendered car park.
        overlay_set_n: samples of each fixed pasted overlay set.
        eval_batch: images per forward pass in evaluation.
    """

    name: str
    steps: int
    image_size: int = 64
    batch_size: int = 16
    net: dict[str, Any] = field(default_factory=dict)
    carpark_pairs: int = 800
    carpark_eval_pairs: int = 400
    carpark_floors: int = 3
    overlay_set_n: int = 400
    eval_batch: int = 50


PRESETS: dict[str, BlindnessPreset] = {
    # The recipes' 64 px CPU network; 800 steps each, about 4 minutes on one core.
    "small": BlindnessPreset(name="small", steps=800),
    # Seconds per training: the tests run this end to end.
    "tiny": BlindnessPreset(
        name="tiny",
        steps=6,
        image_size=32,
        batch_size=4,
        net={"channels": 16, "res_blocks": 1, "res_channels": 8, "embed_dim": 8, "num_codes": 16},
        carpark_pairs=24,
        carpark_eval_pairs=16,
        carpark_floors=2,
        overlay_set_n=16,
        eval_batch=8,
    ),
}
