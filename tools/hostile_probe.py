r"""Hostile inputs against the ``blindkit`` command line, each in its own process (issue 29).

The suite in ``tests/reliability`` holds the cases written down; this probe runs more that the
suite does not name (devices, FIFOs, symlink loops, over-long names, encodings, sizes) and
judges each as a user would see it:

- ``signal``: the process died by a signal (a segfault);
- ``hang``: it ran past ``--timeout`` seconds;
- ``traceback``: a Python traceback reached stderr;
- ``guard``: the error came from the last-resort guard (an error nobody foresaw);
- ``silent``: exit 0 where the case expects a refusal (or exit 2 where it expects success);
- ``lines``: a refusal that is not exactly one ``error:`` line;
- ``changed``: a file of the inputs changed;
- ``unsafe_advice``: the message suggests ``weights_only=False`` (turning off safe loading);
- ``long``: an error line over 400 characters.

One JSON line per case goes to ``OUT/cases.jsonl`` and the counts to stdout as one JSON line::

    OMP_NUM_THREADS=1 python tools/hostile_probe.py --out runs/probe

A tiny checkpoint is trained first (``experiments/tiny_blind``, 2 steps).
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import os
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

GUARD_HINT = "shows the traceback)"
MAX_LINE = 400  # characters: an error line a user can read


@dataclass
class Case:
    """One hostile input: the command (``{ckpt}``, ``{img}``, ``{dir}``... are filled in)."""

    name: str
    argv: list[str | bytes]
    expect: str = "error"  # "error" (exit 2, one line), "ok" (exit 0) or "either"
    setup: Callable[[Path], None] | None = None
    env: dict[str, str] | None = None


def _digest(root: Path) -> dict[str, str]:
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_file() and not p.is_symlink():
            with contextlib.suppress(OSError):
                out[str(p)] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def _blindkit(
    argv: list[str | bytes], cwd: Path, timeout: float, env: dict[str, str] | None
) -> tuple[int | None, str, float]:
    full = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONIOENCODING": "utf-8", **(env or {})}
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "blindkit", *argv],
            cwd=cwd,
            capture_output=True,
            timeout=timeout,
            env=full,
            stdin=subprocess.DEVNULL,
            check=False,
        )
    except subprocess.TimeoutExpired:
        return None, "", time.perf_counter() - t0
    err = proc.stderr.decode("utf-8", "backslashreplace")
    return proc.returncode, err, time.perf_counter() - t0


def judge(case: Case, code: int | None, err: str, changed: bool) -> list[str]:
    """The verdicts of one run (empty: it behaved)."""
    if code is None:
        return ["hang"]
    bad = []
    if code < 0:
        bad.append("signal")
    if "Traceback" in err:
        bad.append("traceback")
    lines = [ln for ln in err.splitlines() if "error:" in ln]
    if any(GUARD_HINT in ln for ln in lines):
        bad.append("guard")
    if (case.expect == "error" and code == 0) or (case.expect == "ok" and code != 0):
        bad.append("silent")
    if code == 2 and len(lines) != 1:
        bad.append("lines")
    if changed:
        bad.append("changed")
    low = err.lower()
    if "weights_only" in low and ("false" in low or "will likely succeed" in low):
        bad.append("unsafe_advice")
    if any(len(ln) > MAX_LINE for ln in lines):
        bad.append("long")
    return bad


def _fixtures(root: Path, timeout: float) -> dict[str, str]:
    """A tiny checkpoint, images of several kinds, a folder of them; returns the names."""
    inputs = root / "inputs"
    inputs.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (40, 48, 3), dtype=np.uint8)
    cv2.imwrite(str(inputs / "photo.png"), img)
    cv2.imwrite(str(inputs / "gray16.png"), (rng.random((40, 40)) * 65535).astype(np.uint16))
    cv2.imwrite(str(inputs / "tiny.png"), img[:1, :1])
    (inputs / "empty.png").write_bytes(b"")
    (inputs / "text.png").write_text("not an image\n")
    (inputs / "photo.jpg").write_bytes(cv2.imencode(".jpg", img)[1].tobytes())
    half = cv2.imencode(".png", img)[1].tobytes()
    (inputs / "truncated.png").write_bytes(half[: len(half) // 2])
    folder = inputs / "folder"
    folder.mkdir(exist_ok=True)
    cv2.imwrite(str(folder / "a.png"), img)
    (folder / "sub.png").mkdir(exist_ok=True)  # a folder with an image's name
    (inputs / "emptydir").mkdir(exist_ok=True)
    loop = inputs / "loop.png"
    if not loop.is_symlink():
        loop.symlink_to(loop)
    dangling = inputs / "dangling.png"
    if not dangling.is_symlink():
        dangling.symlink_to(inputs / "nowhere.png")
    fifo = inputs / "fifo.png"
    if not fifo.exists():
        os.mkfifo(fifo)
    (inputs / "bom.yaml").write_bytes(
        b"\xef\xbb\xbfblindkit_recipe: 1\ncompose: [experiments/tiny_blind]\n"
    )
    (inputs / "utf16.yaml").write_bytes("blindkit_recipe: 1\n".encode("utf-16"))
    (inputs / "tabs.yaml").write_text("blindkit_recipe: 1\nmodel:\n\tclass_path: blind\n")
    (inputs / "garbage.yaml").write_bytes(bytes(rng.integers(0, 256, 4096, dtype=np.uint8)))
    (inputs / "list.yaml").write_text("- 1\n- 2\n")
    (inputs / "model_list.yaml").write_text("blindkit_recipe: 1\nmodel: [1, 2]\n")
    (inputs / "notafolder").write_text("a file\n")
    (inputs / "syntax_plugin.py").write_text("def broken(:\n")
    ckpt = root / "train"
    found = list(ckpt.rglob("last.ckpt"))
    if not found:
        code, err, _ = _blindkit(
            [
                "fit",
                "--config",
                "experiments/tiny_blind",
                "--trainer.max_steps",
                "2",
                "--trainer.limit_val_batches",
                "0",
                "--trainer.default_root_dir",
                str(ckpt),
            ],
            root,
            timeout * 4,
            None,
        )
        if code != 0:
            raise SystemExit(f"could not train the tiny checkpoint: {err[-2000:]}")
        found = list(ckpt.rglob("last.ckpt"))
    good = found[0]
    data = good.read_bytes()
    (inputs / "half.ckpt").write_bytes(data[: len(data) // 2])
    (inputs / "zeros.ckpt").write_bytes(b"\0" * 4096)
    return {"ckpt": str(good), "in": str(inputs)}


def cases() -> list[Case]:
    """The probe's cases: none of them is written down in ``tests/reliability``."""
    rm = ["remove", "--ckpt", "{ckpt}"]
    c = [
        Case("remove a FIFO", [*rm, "{in}/fifo.png", "--out", "{tmp}/o1"]),
        Case("remove a symlink loop", [*rm, "{in}/loop.png", "--out", "{tmp}/o2"]),
        Case("remove a dangling symlink", [*rm, "{in}/dangling.png", "--out", "{tmp}/o3"]),
        Case("remove an empty file", [*rm, "{in}/empty.png", "--out", "{tmp}/o4"]),
        Case("remove text named .png", [*rm, "{in}/text.png", "--out", "{tmp}/o5"]),
        Case("remove a truncated PNG", [*rm, "{in}/truncated.png", "--out", "{tmp}/o6"]),
        Case("remove a 1x1 image", [*rm, "{in}/tiny.png", "--out", "{tmp}/o7"], "either"),
        Case("remove a 16-bit gray PNG", [*rm, "{in}/gray16.png", "--out", "{tmp}/o8"], "ok"),
        Case("remove a character device", [*rm, "/dev/zero", "--out", "{tmp}/o9"]),
        Case("remove an empty folder", [*rm, "{in}/emptydir", "--out", "{tmp}/o10"]),
        Case(
            "remove a folder with a folder named .png",
            [*rm, "{in}/folder", "--out", "{tmp}/o11"],
            "either",
        ),
        Case("remove --out under a file", [*rm, "{in}/photo.png", "--out", "{in}/notafolder/x"]),
        Case("remove --out /dev/full", [*rm, "{in}/photo.png", "--out", "/dev/full"]),
        Case(
            "remove --out with a 300-byte name",
            [*rm, "{in}/photo.png", "--out", "{tmp}/" + "n" * 300],
        ),
        Case(
            "remove a name with a newline",
            [*rm, "{tmp}/new\nline.png", "--out", "{tmp}/o12"],
            "ok",
            setup=lambda t: _copy("{in}/photo.png", t / "new\nline.png"),
        ),
        Case("remove --size 0", [*rm, "{in}/photo.png", "--out", "{tmp}/o13", "--size", "0"]),
        Case("remove --size -8", [*rm, "{in}/photo.png", "--out", "{tmp}/o14", "--size", "-8"]),
        Case(
            "remove --size 1e9",
            [*rm, "{in}/photo.png", "--out", "{tmp}/o15", "--size", "1000000000"],
        ),
        Case(
            "remove --batch-size 0",
            [*rm, "{in}/photo.png", "--out", "{tmp}/o16", "--batch-size", "0"],
        ),
        Case(
            "remove --workers -3", [*rm, "{in}/photo.png", "--out", "{tmp}/o17", "--workers", "-3"]
        ),
        Case(
            "remove --device cuda:7",
            [*rm, "{in}/photo.png", "--out", "{tmp}/o18", "--device", "cuda:7"],
        ),
        Case(
            "remove --device nonsense",
            [*rm, "{in}/photo.png", "--out", "{tmp}/o19", "--device", "tpu"],
        ),
        Case(
            "remove with a folder as --ckpt",
            ["remove", "--ckpt", "{in}", "{in}/photo.png", "--out", "{tmp}/o20"],
        ),
        Case(
            "remove with a half checkpoint",
            ["remove", "--ckpt", "{in}/half.ckpt", "{in}/photo.png", "--out", "{tmp}/o21"],
        ),
        Case(
            "remove with a zero checkpoint",
            ["remove", "--ckpt", "{in}/zeros.ckpt", "{in}/photo.png", "--out", "{tmp}/o22"],
        ),
        Case(
            "remove with /dev/null as --ckpt",
            ["remove", "--ckpt", "/dev/null", "{in}/photo.png", "--out", "{tmp}/o23"],
        ),
        Case(
            "evaluate an empty overlay set",
            ["evaluate", "--ckpt", "{ckpt}", "--overlay-set", "{in}/emptydir", "--out", "{tmp}/e1"],
        ),
        Case(
            "evaluate --out under a file",
            [
                "evaluate",
                "--ckpt",
                "{ckpt}",
                "--overlay-set",
                "{in}/emptydir",
                "--out",
                "{in}/notafolder/e",
            ],
        ),
        Case("fit a missing recipe", ["fit", "--config", "{tmp}/none.yaml"]),
        Case("fit a folder as recipe", ["fit", "--config", "{in}"]),
        Case("fit /dev/null as recipe", ["fit", "--config", "/dev/null"]),
        Case("fit a FIFO as recipe", ["fit", "--config", "{in}/fifo.png"]),
        Case("fit a UTF-16 recipe", ["fit", "--config", "{in}/utf16.yaml"]),
        Case("fit a recipe indented by tabs", ["fit", "--config", "{in}/tabs.yaml"]),
        Case("fit a binary recipe", ["fit", "--config", "{in}/garbage.yaml"]),
        Case("fit a list as recipe", ["fit", "--config", "{in}/list.yaml"]),
        Case("fit model: a list", ["fit", "--config", "{in}/model_list.yaml"]),
        Case(
            "fit max_steps abc",
            ["fit", "--config", "experiments/tiny_blind", "--trainer.max_steps", "abc"],
        ),
        Case(
            "fit batch_size 0",
            [
                "fit",
                "--config",
                "experiments/tiny_blind",
                "--data.init_args.batch_size",
                "0",
                "--trainer.max_steps",
                "1",
            ],
        ),
        Case(
            "fit image_size 7",
            [
                "fit",
                "--config",
                "experiments/tiny_blind",
                "--data.init_args.image_size",
                "7",
                "--trainer.max_steps",
                "1",
            ],
        ),
        Case(
            "fit default_root_dir is a file",
            [
                "fit",
                "--config",
                "experiments/tiny_blind",
                "--trainer.max_steps",
                "1",
                "--trainer.default_root_dir",
                "{in}/notafolder",
            ],
        ),
        Case(
            "fit seed -1",
            [
                "fit",
                "--config",
                "experiments/tiny_blind",
                "--trainer.max_steps",
                "1",
                "--seed_everything",
                "-1",
            ],
        ),
        Case(
            "fit lr inf",
            [
                "fit",
                "--config",
                "experiments/tiny_blind",
                "--trainer.max_steps",
                "1",
                "--model.init_args.lr",
                "inf",
            ],
        ),
        Case(
            "fit precision 7",
            [
                "fit",
                "--config",
                "experiments/tiny_blind",
                "--trainer.max_steps",
                "1",
                "--trainer.precision",
                "7",
            ],
        ),
        Case(
            "fit resume from a half checkpoint",
            ["fit", "--config", "experiments/tiny_blind", "--ckpt_path", "{in}/half.ckpt"],
        ),
        Case("validate a recipe with a BOM", ["recipe", "validate", "{in}/bom.yaml"], "either"),
        Case("validate a FIFO", ["recipe", "validate", "{in}/fifo.png"]),
        Case(
            "export to /dev/full",
            [
                "export",
                "--ckpt",
                "{ckpt}",
                "--format",
                "pt2",
                "--part",
                "encoder",
                "--out",
                "/dev/full",
            ],
        ),
        Case(
            "export an unknown format",
            ["export", "--ckpt", "{ckpt}", "--format", "tflite", "--out", "{tmp}/x"],
        ),
        Case(
            "preview --out under a file",
            [
                "data",
                "preview",
                "--config",
                "experiments/tiny_blind",
                "--out",
                "{in}/notafolder/p.png",
            ],
        ),
        Case(
            "preview --out a folder",
            ["data", "preview", "--config", "experiments/tiny_blind", "--out", "{in}/emptydir"],
        ),
        Case(
            "overlay-set --n 0",
            [
                "data",
                "overlay-set",
                "--config",
                "experiments/tiny_blind",
                "--n",
                "0",
                "--out",
                "{tmp}/s1",
            ],
        ),
        Case(
            "overlay-set --n -5",
            [
                "data",
                "overlay-set",
                "--config",
                "experiments/tiny_blind",
                "--n",
                "-5",
                "--out",
                "{tmp}/s2",
            ],
        ),
        Case(
            "a plugin with a syntax error",
            ["--plugins", "{in}/syntax_plugin.py", "plugins", "list"],
        ),
        Case(
            "BLINDKIT_PLUGINS names nothing",
            ["plugins", "list"],
            "ok",
            env={"BLINDKIT_PLUGINS": "/nonexistent/x.py"},
        ),
        Case(
            "BLINDKIT_MAX_IMAGE_PIXELS is text",
            [*rm, "{in}/photo.png", "--out", "{tmp}/o24"],
            env={"BLINDKIT_MAX_IMAGE_PIXELS": "lots"},
        ),
        Case(
            "BLINDKIT_PROGRESS is text",
            ["fit", "--config", "experiments/tiny_blind", "--trainer.max_steps", "1"],
            env={"BLINDKIT_PROGRESS": "fancy"},
        ),
        Case(
            "fit into a root whose name is not UTF-8",
            [
                "fit",
                "--config",
                "experiments/tiny_blind",
                "--trainer.max_steps",
                "1",
                "--trainer.default_root_dir",
                b"root-\xff",
            ],
            "ok",
        ),
        Case(
            "validate a recipe whose name is not UTF-8",
            ["recipe", "validate", b"recipe-\xe9.yaml"],
            "ok",
            setup=lambda t: (t / os.fsdecode(b"recipe-\xe9.yaml")).write_text(
                "blindkit_recipe: 1\ncompose: [experiments/tiny_blind]\n"
            ),
        ),
        Case(
            "fit with max_time of one second",
            ["fit", "--config", "experiments/tiny_blind", "--trainer.max_time", "00:00:00:01"],
            "ok",
        ),
        Case("an unknown command", ["frobnicate"]),
        Case("an option with no value", ["remove", "--ckpt"]),
    ]
    return c


_FILL: dict[str, str] = {}


def _copy(src: str, dst: Path) -> None:
    dst.write_bytes(Path(src.format(**_FILL)).read_bytes())


def _fill(arg: str | bytes, names: dict[str, str]) -> str | bytes:
    return arg if isinstance(arg, bytes) else arg.format(**names)


def main(argv: list[str] | None = None) -> int:
    """Run every case; print the counts as one JSON line."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, required=True, help="work folder (kept)")
    p.add_argument("--timeout", type=float, default=120.0, help="seconds per case")
    p.add_argument("-k", default="", help="only cases whose name holds this")
    args = p.parse_args(argv)
    root = args.out.resolve()
    root.mkdir(parents=True, exist_ok=True)
    names = _fixtures(root, args.timeout)
    _FILL.update(names)
    counts: Counter[str] = Counter()
    bad_cases = []
    with open(root / "cases.jsonl", "w") as log:
        for i, case in enumerate(c for c in cases() if args.k in c.name):
            tmp = root / "work" / f"{i:03d}"
            tmp.mkdir(parents=True, exist_ok=True)
            names["tmp"] = str(tmp)
            if case.setup is not None:
                case.setup(tmp)
            before = _digest(Path(names["in"]))
            code, err, secs = _blindkit(
                [_fill(a, names) for a in case.argv], tmp, args.timeout, case.env
            )
            verdict = judge(case, code, err, _digest(Path(names["in"])) != before)
            counts.update(verdict or ["ok"])
            lines = [ln for ln in err.splitlines() if "error:" in ln]
            row = {
                "case": case.name,
                "code": code,
                "verdict": verdict,
                "s": round(secs, 1),
                "error": lines[0][:600] if lines else err.strip().splitlines()[-1:],
            }
            log.write(json.dumps(row) + "\n")
            if verdict:
                bad_cases.append(row)
            print(json.dumps(row), file=sys.stderr, flush=True)
    print(
        json.dumps(
            {
                "cases": sum(1 for c in cases() if args.k in c.name),
                **counts,
                "bad": [r["case"] for r in bad_cases],
            }
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
