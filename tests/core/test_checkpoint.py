"""``blindkit.checkpoint.load_vqvae``: malformed checkpoints are one line naming file and key."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import pytest
import torch

from blindkit.checkpoint import NET_CONFIG_KEY, CheckpointError, load_vqvae
from blindkit.models import VQVAE2


def _ckpt(tiny: dict[str, Any], old: bool = False) -> dict[str, Any]:
    """What a VQ task writes: the network under ``net.`` and its sizes beside it."""
    net = VQVAE2(**tiny)
    state = {f"net.{k}": v for k, v in net.state_dict().items()}
    state["siamese_scale"] = torch.tensor(-1.0)
    ckpt: dict[str, Any] = {"state_dict": state, "hyper_parameters": {"omega": 1.0}}
    if old:
        ckpt["hyper_parameters"]["net_config"] = net.config
    else:
        ckpt[NET_CONFIG_KEY] = net.config
    return ckpt


def _save(ckpt: dict[str, Any], path: Path) -> Path:
    torch.save(ckpt, path)
    return path


def _error(path: Path) -> str:
    with pytest.raises(CheckpointError) as info:
        load_vqvae(path)
    message = str(info.value)
    assert "\n" not in message and str(path) in message, message
    return message


@pytest.mark.parametrize("old", [False, True])
def test_both_formats_load(tmp_path: Path, tiny_net_kwargs: dict[str, Any], old: bool) -> None:
    ckpt = _ckpt(tiny_net_kwargs, old)
    net = load_vqvae(_save(ckpt, tmp_path / "a.ckpt"))
    assert not net.training and net.config["channels"] == tiny_net_kwargs["channels"]
    w = "enc_b.net.0.weight"
    assert torch.equal(net.state_dict()[w], ckpt["state_dict"][f"net.{w}"])


def _set(key: str, value: Any):
    def edit(c: dict[str, Any]) -> None:
        c[NET_CONFIG_KEY][key] = value

    return edit


@pytest.mark.parametrize(
    ("edit", "expected"),
    [
        (_set("chanels", 32), "unknown key 'chanels' in blindkit_net_config (VQVAE2 takes"),
        (_set("channels", -4), "blindkit_net_config.channels must be a positive int, got -4"),
        (_set("channels", "32"), "blindkit_net_config.channels must be a positive int, got '32'"),
        (_set("channels", True), "blindkit_net_config.channels must be a positive int, got True"),
        (_set("channels", 10**6), "the weights do not fit its network sizes ("),
        (_set("channels", 10**12), "cannot rebuild VQVAE2 from blindkit_net_config: Storage"),
        (_set("num_codes", [32]), "num_codes must be a positive int or [top, bottom], got [32]"),
        (_set("decay", 1.5), "decay must be a number in (0, 1), got 1.5"),
        (_set("beta", math.nan), "beta must be a number >= 0, got nan"),
        (_set("codebook_init", "x"), "codebook_init must be one of kmeans, sample, random"),
        (lambda c: c.update({NET_CONFIG_KEY: [1]}), "'blindkit_net_config' must be a mapping"),
        (lambda c: c.pop(NET_CONFIG_KEY), "has no network sizes ('blindkit_net_config')"),
        (
            lambda c: c.update(state_dict=[1, 2]),
            "'state_dict' must be a mapping of tensors, got list",
        ),
        (lambda c: c.update(hyper_parameters="x"), "'hyper_parameters' must be a mapping, got str"),
        (lambda c: c.update(state_dict={"x": torch.ones(1)}), "holds no weight under 'net.'"),
        (
            lambda c: c["state_dict"].update({"net.dec.net.0.bias": 3}),
            "state_dict entry 'dec.net.0.bias' is a int, not a tensor",
        ),
        (
            lambda c: c["state_dict"].pop("net.dec.net.0.weight"),
            "1 missing: dec.net.0.weight",
        ),
        (
            lambda c: c["state_dict"].update({"net.extra": torch.ones(1)}),
            "1 unexpected: extra",
        ),
        (
            lambda c: c["state_dict"]["net.enc_b.net.0.weight"].fill_(math.nan),
            "weight 'enc_b.net.0.weight' holds NaN values",
        ),
        (
            lambda c: c["state_dict"]["net.quantize_b.embedding"].fill_(math.inf),
            "weight 'quantize_b.embedding' holds infinite values",
        ),
    ],
)
def test_malformed_checkpoints_are_one_line(
    tmp_path: Path, tiny_net_kwargs: dict[str, Any], edit, expected: str
) -> None:
    ckpt = _ckpt(tiny_net_kwargs)
    edit(ckpt)
    message = _error(_save(ckpt, tmp_path / "bad.ckpt"))
    assert expected in message, message


def test_old_format_keys_are_named_as_such(tmp_path: Path, tiny_net_kwargs: dict[str, Any]) -> None:
    ckpt = _ckpt(tiny_net_kwargs, old=True)
    ckpt["hyper_parameters"]["net_config"]["embed_dim"] = 0
    message = _error(_save(ckpt, tmp_path / "old.ckpt"))
    assert "hyper_parameters.net_config.embed_dim must be a positive int, got 0" in message


def test_a_size_mismatch_is_one_line(tmp_path: Path, tiny_net_kwargs: dict[str, Any]) -> None:
    ckpt = _ckpt(tiny_net_kwargs)
    ckpt[NET_CONFIG_KEY]["channels"] = 2 * tiny_net_kwargs["channels"]
    message = _error(_save(ckpt, tmp_path / "sizes.ckpt"))
    assert "enc_b.net.0.weight (file [16, 3, 4, 4], sizes say [32, 3, 4, 4])" in message
    assert "and " in message and "more" in message  # long lists are cut


class _Payload:
    def __reduce__(self):
        return (os.system, ("echo should-never-run",))


@pytest.mark.parametrize("content", ["pickle", "garbage", "not-a-dict"])
def test_unreadable_files_keep_one_line_of_torch(tmp_path: Path, content: str) -> None:
    path = tmp_path / "x.ckpt"
    if content == "pickle":
        torch.save({"state_dict": {}, "payload": _Payload()}, path)
    elif content == "garbage":
        path.write_bytes(b"garbage")
    else:
        torch.save([1, 2], path)
    message = _error(path)
    assert "weights_only` set to `False`" not in message and "trusted source" not in message
    if content == "pickle":
        assert "refused by the safe loader: the checkpoint holds a callable (posix.system) in payload" in message
    elif content == "garbage":
        assert "refused by the safe loader" in message
    else:
        assert "is not a Lightning checkpoint" in message
