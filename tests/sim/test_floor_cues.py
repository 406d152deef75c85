"""Floor cues must survive 64 px: a storey model can only read what the pixels carry."""

from __future__ import annotations

import numpy as np
import torch

from blindkit.data.io import read_image
from blindkit.sim.carpark.writer import CarparkData, write_run


def test_floor_cues_cover_enough_pixels_at_64_px(tmp_path):
    torch.set_num_threads(1)
    frames = {}
    for cues in (False, True):
        data = CarparkData(size=64, floors=2, spacing=6.0, floor_cues=cues)
        write_run(tmp_path / str(cues), data, "D1T1", ["centre"], progress=False)
        files = sorted((tmp_path / str(cues) / "D1T1" / "centre" / "images").glob("*.png"))
        frames[cues] = [read_image(f).numpy() for f in files]
    changed = [
        float((np.abs(a - b).max(0) > 0.1).mean())
        for a, b in zip(frames[False], frames[True], strict=True)
    ]
    # The cues change only the painted bands ...
    assert max(changed) < 0.25
    # ... and cover 2.4 % of the pixels on average (the first, 0.25-0.5 m bands: 0.9 %, too
    # few for any pose model to tell the storeys apart, docs/localisation.md).
    assert float(np.mean(changed)) > 0.015
