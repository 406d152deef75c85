"""``retain_freed_memory`` stops the page faults of large freed blocks (issue 11, item 2).

Each case runs in a fresh interpreter: the setting is process-wide and cannot be undone, and
the test process must keep glibc's defaults for the other tests.
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys

import pytest

import blindkit.allocator
import blindkit.cli as cli
from blindkit.allocator import retain_freed_memory

GLIBC = platform.system() == "Linux" and platform.libc_ver()[0] == "glibc"
needs_glibc = pytest.mark.skipif(not GLIBC, reason="mallopt is glibc's: Linux with glibc only")

# Allocates, touches and frees a 64 MiB block 20 times (over glibc's 32 MiB mmap ceiling) and
# prints what retain_freed_memory returned and the minor page faults per round.
_PROBE = """
import ctypes, importlib.util, resource, sys
spec = importlib.util.spec_from_file_location("allocator", sys.argv[2])  # no torch import
allocator = importlib.util.module_from_spec(spec)
spec.loader.exec_module(allocator)
retain_freed_memory = allocator.retain_freed_memory
applied = retain_freed_memory() if sys.argv[1] == "retain" else None
libc = ctypes.CDLL(None)
libc.malloc.restype, libc.malloc.argtypes = ctypes.c_void_p, (ctypes.c_size_t,)
libc.free.argtypes = (ctypes.c_void_p,)
n = 64 << 20
def round_():
    p = libc.malloc(n)
    ctypes.memset(p, 1, n)
    libc.free(p)
round_()
f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(20):
    round_()
print(applied, (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0) / 20)
"""


def _probe(mode: str, **env: str) -> tuple[str, float]:
    full = {k: v for k, v in os.environ.items() if not k.startswith(("MALLOC_", "BLINDKIT_RET"))}
    full.pop("GLIBC_TUNABLES", None)
    out = subprocess.run(
        [sys.executable, "-c", _PROBE, mode, blindkit.allocator.__file__],
        env={**full, **env},
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
    ).stdout.split()
    return out[0], float(out[1])


@needs_glibc
def test_retained_blocks_are_reused_without_page_faults() -> None:
    # 64 MiB is 16,384 pages: glibc's default maps and faults them in on every round.
    applied, faults = _probe("retain")
    _, faults_default = _probe("system")
    assert applied == "True"
    assert faults_default > 8000
    assert faults < 100


@needs_glibc
@pytest.mark.parametrize(
    "env",
    [
        {"BLINDKIT_RETAIN_FREED_MEMORY": "0"},
        {"MALLOC_MMAP_THRESHOLD_": "131072"},
        {"GLIBC_TUNABLES": "glibc.malloc.trim_threshold=131072"},
    ],
    ids=["opt-out", "malloc-env", "tunable"],
)
def test_the_users_own_choice_is_kept(env: dict[str, str]) -> None:
    applied, faults = _probe("retain", **env)
    assert applied == "False"
    assert faults > 8000  # the user's (default) thresholds still apply


def test_limit_out_of_range_names_the_range() -> None:
    with pytest.raises(ValueError, match="1 MiB to 2 GiB"):
        retain_freed_memory(4096)


def test_every_command_runs_with_it(monkeypatch, capsys) -> None:
    calls: list[int] = []
    monkeypatch.setattr(cli, "retain_freed_memory", lambda: calls.append(1) or True)
    assert cli.main(["plugins", "list"]) == 0
    capsys.readouterr()
    assert calls == [1]
