"""tools/seedshift.py shifts torch's and Lightning's global seeds by $SEED_SHIFT."""

import os
import subprocess
import sys
from pathlib import Path

TOOLS = Path(__file__).resolve().parents[2] / "tools"

PROBE = """
import torch, lightning.pytorch as pl
import seedshift  # noqa: F401
torch.manual_seed(0); a = torch.rand(3)
pl.seed_everything(0, verbose=False); b = torch.rand(3)
seedshift._manual_seed(SHIFT); c = torch.rand(3)
print(int(torch.equal(a, c)), int(torch.equal(b, c)))
"""


def _probe(shift: int) -> str:
    env = {**os.environ, "SEED_SHIFT": str(shift), "PYTHONPATH": str(TOOLS)}
    code = PROBE.replace("SHIFT", str(shift))
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    return out.stdout.split()


def test_both_seed_functions_are_shifted() -> None:
    assert _probe(3) == ["1", "1"]  # seed 0 draws what seed 3 draws


def test_no_shift_is_the_identity() -> None:
    assert _probe(0) == ["1", "1"]
