"""Malformed checkpoints against every command that reads one: one line naming the file.

Each case edits the session's real checkpoint (types, keys, sizes, non-finite weights), cuts
it, or replaces it by something that is not a checkpoint at all (zero bytes, text, a pickle
payload). Every command must answer with one ``error:`` line naming the file (exit 2, no
traceback), write nothing, and leave the file as it was.
"""

from __future__ import annotations

import copy
import io
import pickle
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import pytest
import torch
from reliability_helpers import TINY_RECIPE, Untouched, one_line_error, run, smooth

NET_KEY = "blindkit_net_config"
WEIGHT = "net.enc_b.net.0.weight"
NET_WEIGHT = WEIGHT.removeprefix("net.")


class _Payload:
    """Unpickling this would create ``marker`` (the safe loader must refuse it)."""

    marker = ""

    def __reduce__(self) -> tuple[Any, ...]:
        return (Path.touch, (Path(self.marker),))


def _edit(fn: Callable[[dict[str, Any]], Any]) -> Callable[[dict[str, Any], Path], None]:
    def write(ckpt: dict[str, Any], path: Path) -> None:
        c = copy.deepcopy(ckpt)
        out = fn(c)
        torch.save(c if out is None else out, path)

    return write


def _raw(data: bytes) -> Callable[[dict[str, Any], Path], None]:
    return lambda ckpt, path: path.write_bytes(data)


def _truncated(ckpt: dict[str, Any], path: Path) -> None:
    buf = io.BytesIO()
    torch.save(ckpt, buf)
    path.write_bytes(buf.getvalue()[: len(buf.getvalue()) // 2])


def _payload(ckpt: dict[str, Any], path: Path) -> None:
    p = _Payload()
    p.marker = str(path.parent / "PWNED")
    path.write_bytes(pickle.dumps({"state_dict": {}, "x": p}))


def _payload_in_torch(ckpt: dict[str, Any], path: Path) -> None:
    p = _Payload()
    p.marker = str(path.parent / "PWNED")
    c = copy.deepcopy(ckpt)
    c["hyper_parameters"]["evil"] = p
    torch.save(c, path)


class _Exec:
    """An ``exec`` payload, as a tampered callback state would hold it."""

    marker = ""

    def __reduce__(self) -> tuple[Any, ...]:
        return (exec, (f"open({self.marker!r}, 'w').close()",))


def _exec_in_callbacks(ckpt: dict[str, Any], path: Path) -> None:
    p = _Exec()
    p.marker = str(path.parent / "PWNED")
    c = copy.deepcopy(ckpt)
    c["callbacks"] = {"ModelCheckpoint": {"hook": p}}
    torch.save(c, path)


def _set(key: str, value: Any) -> Callable[[dict[str, Any]], None]:
    def edit(c: dict[str, Any]) -> None:
        c[NET_KEY][key] = value

    return edit


def _weights(fn: Callable[[torch.Tensor], torch.Tensor]) -> Callable[[dict[str, Any]], None]:
    def edit(c: dict[str, Any]) -> None:
        c["state_dict"][WEIGHT] = fn(c["state_dict"][WEIGHT])

    return edit


def _drop(c: dict[str, Any]) -> None:
    del c["state_dict"][WEIGHT]


#: name -> (writer, text the error line must hold besides the file name).
CASES: dict[str, tuple[Callable[[dict[str, Any], Path], None], str]] = {
    "zero-bytes": (_raw(b""), ""),
    "text": (_raw(b"hello, I am not a checkpoint\n"), ""),
    "truncated": (_truncated, ""),
    "pickle-payload": (_payload, ""),
    "payload-in-hparams": (_payload_in_torch, ""),
    "exec-in-callbacks": (_exec_in_callbacks, "builtins.exec) in callbacks.ModelCheckpoint"),
    "not-a-dict": (_edit(lambda c: [1, 2, 3]), ""),
    "no-state-dict": (_edit(lambda c: {"epoch": 1}), "state_dict"),
    "state-dict-list": (_edit(lambda c: c.update(state_dict=[1, 2])), "state_dict"),
    "state-dict-of-strings": (_edit(lambda c: c.update(state_dict={WEIGHT: "x"})), ""),
    "hparams-string": (_edit(lambda c: c.update(hyper_parameters="x")), "hyper_parameters"),
    "net-config-list": (_edit(lambda c: c.update({NET_KEY: [32]})), NET_KEY),
    "no-net-config": (_edit(lambda c: c.pop(NET_KEY) and None), ""),
    "unknown-size-key": (_edit(_set("chanels", 32)), "chanels"),
    "negative-channels": (_edit(_set("channels", -4)), "channels"),
    "string-channels": (_edit(_set("channels", "32")), "channels"),
    "bool-channels": (_edit(_set("channels", True)), "channels"),
    "float-channels": (_edit(_set("channels", 32.5)), "channels"),
    "zero-codes": (_edit(_set("num_codes", 0)), "num_codes"),
    "huge-channels": (_edit(_set("channels", 10**9)), "channels"),
    "sizes-differ": (_edit(_set("channels", 16)), ""),
    "nan-weights": (_edit(_weights(lambda w: torch.full_like(w, float("nan")))), "NaN"),
    "inf-weights": (_edit(_weights(lambda w: torch.full_like(w, float("inf")))), "holds"),
    "wrong-shape": (_edit(_weights(lambda w: w[:1])), NET_WEIGHT),
    "missing-weight": (_edit(_drop), NET_WEIGHT),
    "int-weights": (_edit(_weights(lambda w: w.long())), NET_WEIGHT),
    "huge-train-size": (
        _edit(lambda c: c.update(blindkit_train_size=[60000, 60000])),
        "blindkit_train_size",
    ),
}

#: Cases whose file is refused by every reader, even one that checks only what it needs.
ALWAYS = [
    "zero-bytes",
    "text",
    "truncated",
    "pickle-payload",
    "payload-in-hparams",
    "exec-in-callbacks",
    "huge-train-size",
    "not-a-dict",
    "no-state-dict",
    "state-dict-list",
    "hparams-string",
]


@pytest.fixture
def image(tmp_path: Path) -> Path:
    path = tmp_path / "photo.png"
    cv2.imwrite(str(path), smooth(32, 32))
    return path


def _write_case(name: str, ckpt_dict: dict[str, Any], tmp_path: Path) -> Path:
    path = tmp_path / f"{name}.ckpt"
    CASES[name][0](ckpt_dict, path)
    return path


def _check(res: Any, path: Path, tmp_path: Path, extra: str) -> None:
    line = one_line_error(res, path)
    assert extra in line
    assert "weights_only=False" not in res.err and "will likely succeed" not in res.err
    assert not (tmp_path / "PWNED").exists(), "a pickle payload ran"
    assert not (tmp_path / "out").exists(), "an output was written for a bad checkpoint"


@pytest.mark.parametrize("name", list(CASES))
def test_evaluate(name: str, ckpt_dict: dict, overlay_set: Path, tmp_path: Path) -> None:
    path = _write_case(name, ckpt_dict, tmp_path)
    keep = Untouched(path, overlay_set)
    res = run("evaluate", "--ckpt", path, "--overlay-set", overlay_set, "--out", tmp_path / "out")
    _check(res, path, tmp_path, CASES[name][1])
    keep.check()


@pytest.mark.parametrize("name", [*ALWAYS, "nan-weights", "negative-channels"])
def test_evaluate_baseline(
    name: str, ckpt: Path, ckpt_dict: dict, overlay_set: Path, tmp_path: Path
) -> None:
    path = _write_case(name, ckpt_dict, tmp_path)
    keep = Untouched(path, overlay_set, ckpt)
    res = run(
        "evaluate",
        *("--ckpt", ckpt, "--baseline-ckpt", path),
        *("--overlay-set", overlay_set, "--out", tmp_path / "out"),
        "--no-progress",
    )
    _check(res, path, tmp_path, CASES[name][1])
    keep.check()


@pytest.mark.parametrize("name", list(CASES))
def test_remove(name: str, ckpt_dict: dict, image: Path, tmp_path: Path) -> None:
    path = _write_case(name, ckpt_dict, tmp_path)
    keep = Untouched(path, image)
    res = run("remove", image, "--ckpt", path, "--out", tmp_path / "out", "--no-progress")
    _check(res, path, tmp_path, CASES[name][1])
    keep.check()


@pytest.mark.parametrize("name", [*ALWAYS, "nan-weights", "string-channels", "wrong-shape"])
def test_export(name: str, ckpt_dict: dict, tmp_path: Path) -> None:
    path = _write_case(name, ckpt_dict, tmp_path)
    keep = Untouched(path)
    out = tmp_path / "out" / "enc.pt"
    res = run("export", "--ckpt", path, "--format", "torchscript", "--out", out)
    _check(res, path, tmp_path, CASES[name][1])
    keep.check()


#: What ``--ckpt_path`` of the Lightning commands must refuse (it loads the state dict into
#: the recipe's model; sizes are the recipe's).
RESUME = [*ALWAYS, "state-dict-of-strings", "sizes-differ", "wrong-shape", "missing-weight"]


@pytest.mark.parametrize("command", ["validate", "fit"])
@pytest.mark.parametrize("name", RESUME)
def test_ckpt_path(command: str, name: str, ckpt_dict: dict, tmp_path: Path) -> None:
    path = _write_case(name, ckpt_dict, tmp_path)
    keep = Untouched(path)
    res = run(
        command,
        *("--config", TINY_RECIPE, "--ckpt_path", path),
        *("--trainer.default_root_dir", tmp_path / "out"),
    )
    _check(res, path, tmp_path, "")
    keep.check()


def test_ckpt_path_naming_another_model_is_refused_before_import(
    ckpt_dict: dict, tmp_path: Path
) -> None:
    c = copy.deepcopy(ckpt_dict)
    c["hyper_parameters"]["_class_path"] = "reliability_evil_module.Model"
    path = tmp_path / "other.ckpt"
    torch.save(c, path)
    res = run("validate", "--config", TINY_RECIPE, "--ckpt_path", path)
    one_line_error(res, path, "reliability_evil_module.Model")


def test_a_folder_as_checkpoint(tmp_path: Path, overlay_set: Path) -> None:
    res = run("evaluate", "--ckpt", tmp_path, "--overlay-set", overlay_set, "--out", "out")
    one_line_error(res, tmp_path)
