"""The value checks of a composed configuration: one table of key patterns, rules and reasons.

Whatever wrote a value -- a recipe, a later ``--config``, an override or a command-line flag --
the composed configuration is checked once, with the same rules, before anything is built:
:func:`check_values` walks it and refuses the first value that breaks its rule in :data:`RULES`
(a key pattern, the rule, and the constructor contract it comes from), and any NaN anywhere.
:class:`Origins` names where the value came from, so the one line reads::

    --model.init_args.omega: -1.0 is out of range (must be >= 0) (from --model.init_args.omega)
    bad.yaml: model.init_args.omega: -1.0 is out of range (must be >= 0) (from bad.yaml)

Rules judge numbers only (``int``/``float``, not ``bool``); a value of another type is left to
the parser, which names the type it expects. Seeds are the exception: a seed must be an
``int`` in ``[0, 2**32 - 1]`` (what NumPy's generator takes), so ``1e23`` is refused here.

Example:
    >>> check_values({"trainer": {"max_steps": -1}}, Origins())  # -1: Lightning's "no limit"
    >>> check_values({"trainer": {"max_steps": -5}}, Origins())
    Traceback (most recent call last):
    ...
    blindkit.recipe_values.ValueRefused: trainer.max_steps: -5 is out of range (must be an int >= -1) (from the default)
"""

from __future__ import annotations

import fnmatch
import math
import re
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from blindkit.error_lines import shown_value
from blindkit.recipe_yaml import RecipeError

__all__ = [
    "MAX_SEED",
    "RULES",
    "Origins",
    "Rule",
    "ValueRefused",
    "check_values",
    "rules_markdown",
]

#: The largest seed: NumPy's generators take seeds in ``[0, 2**32 - 1]``.
MAX_SEED = 2**32 - 1


class ValueRefused(RecipeError):
    """A value of the composed configuration breaks its rule; one line naming key and origin."""


#: A check: ``None`` when the value is allowed, else what is wrong (``is out of range (...)``).
Check = Callable[[Any], "str | None"]


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _int(low: int, high: int | None = None, *, floats: bool = False) -> Check:
    """An int in ``[low, high]``; a float is the parser's to refuse unless ``floats``."""
    must = f"must be an int >= {low}" if high is None else f"must be an int in [{low}, {high}]"

    def check(v: Any) -> str | None:
        if not _number(v) or (isinstance(v, float) and not floats and math.isfinite(v)):
            return None
        if isinstance(v, float) or v < low or (high is not None and v > high):
            return f"is out of range ({must})"
        return None

    return check


def _real(
    low: float, high: float | None = None, *, open_low: bool = False, open_high: bool = False
) -> Check:
    lo = f"> {low:g}" if open_low else f">= {low:g}"
    hi = "" if high is None else (f" and < {high:g}" if open_high else f" and <= {high:g}")
    must = f"must be {lo}{hi}"

    def check(v: Any) -> str | None:
        if not _number(v):
            return None
        if not math.isfinite(v):
            return "must be a finite number"
        bad_low = v <= low if open_low else v < low
        bad_high = high is not None and (v >= high if open_high else v > high)
        return f"is out of range ({must})" if bad_low or bad_high else None

    return check


def _either(*checks: Check, must: str) -> Check:
    """Allowed when any of ``checks`` allows it."""

    def check(v: Any) -> str | None:
        if not _number(v):
            return None
        if isinstance(v, float) and not math.isfinite(v):
            return "must be a finite number"
        return None if any(c(v) is None for c in checks) else f"is out of range ({must})"

    return check


def _fraction_or_count(v: Any) -> str | None:
    """Lightning's ``limit_*_batches``: a fraction in [0, 1] or a number of batches >= 0."""
    whole = isinstance(v, float) and v.is_integer() and v >= 1  # 4.0: the parser's 4
    check = _int(0) if isinstance(v, int) else _real(1.0) if whole else _real(0.0, 1.0)
    problem = check(v)
    return (
        None
        if problem is None
        else problem.split(" (")[0] + (" (must be a fraction in [0, 1] or an int >= 0)")
    )


def _interval(v: Any) -> str | None:
    """Lightning's ``val_check_interval``: a fraction of the epoch in (0, 1] or batches >= 1."""
    whole = isinstance(v, float) and v.is_integer() and v >= 1
    check = (
        _int(1)
        if isinstance(v, int)
        else _real(0.0, open_low=True)
        if whole
        else (_real(0.0, 1.0, open_low=True))
    )
    problem = check(v)
    return (
        None
        if problem is None
        else problem.split(" (")[0] + (" (must be a fraction in (0, 1] or an int >= 1)")
    )


def _seed(v: Any) -> str | None:
    if isinstance(v, bool) or v is None or not _number(v):
        return None  # true: a random seed (LightningCLI); a string is the parser's to refuse
    return _int(0, MAX_SEED, floats=True)(v)


def _pair_or_one(one: Check, must: str) -> Check:
    """An int checked by ``one``, or a pair of them (``[top, bottom]``, ``[H, W]``)."""

    def check(v: Any) -> str | None:
        items = list(v) if isinstance(v, (list, tuple)) else [v]
        if isinstance(v, (list, tuple)) and len(items) != 2:
            return f"is not one value or a pair ({must})"
        return next((f"{p.split(' (')[0]} ({must})" for p in map(one, items) if p), None)

    return check


def _multiple_of_8(v: Any) -> str | None:
    if not _number(v):
        return None
    if isinstance(v, float) or v < 8 or v % 8:
        return "is out of range (must be an int >= 8, divisible by 8)"
    return None


def _betas(v: Any) -> str | None:
    if not isinstance(v, (list, tuple)):
        return None
    if len(v) != 2:
        return "is not a pair (must be two numbers in [0, 1))"
    problems = [_real(0.0, 1.0, open_high=True)(b) for b in v]
    return next(
        (p.split(" (")[0] + " (must be two numbers in [0, 1))" for p in problems if p), None
    )


def _precisions() -> tuple[Any, ...]:
    import typing

    try:
        from lightning.fabric.plugins.precision.precision import _PRECISION_INPUT
    except ImportError:  # another Lightning: leave precision to the parser
        return ()
    out: list[Any] = []
    for arg in typing.get_args(_PRECISION_INPUT):
        out += list(typing.get_args(arg)) or [arg]
    return tuple(out)


def _precision(v: Any) -> str | None:
    allowed = _precisions()
    if not allowed or v is None or v == "auto" or v in allowed:
        return None
    return f"is not a precision Lightning knows (one of {', '.join(map(str, allowed))}, or auto)"


@dataclass(frozen=True)
class Rule:
    """One row of :data:`RULES`.

    Attributes:
        pattern: a dotted key of the composed configuration, ``*`` matching any part of it
            (``model.*omega``: ``omega`` of the model or of any of its components).
        check: ``None`` when the value is allowed, else what is wrong with it.
        reason: the contract it enforces (which constructor refuses or misuses the value).
    """

    pattern: str
    check: Check
    reason: str


_LOSS = "loss weight of the objective (tasks.blind / tasks.base): a weight < 0 rewards the term"
_NET = "VQVAE2 sizes (the checks of a checkpoint's blindkit_net_config)"
_OPT = "torch.optim: refused by the optimiser at its first step, or never training"

#: Every value rule, in one place (:func:`rules_markdown` prints it for the docs).
RULES: tuple[Rule, ...] = (
    Rule("seed_everything", _seed, "NumPy seeds are ints in [0, 2**32 - 1]; true: a random one"),
    Rule("trainer.max_steps", _int(-1), "Lightning: -1 is no limit, other negatives are refused"),
    Rule("trainer.min_steps", _int(0), "Lightning Trainer"),
    Rule("trainer.max_epochs", _int(-1), "Lightning: -1 is no limit"),
    Rule("trainer.min_epochs", _int(0), "Lightning Trainer"),
    Rule("trainer.val_check_interval", _interval, "Lightning: fraction of an epoch, or batches"),
    Rule("trainer.check_val_every_n_epoch", _int(1), "Lightning Trainer"),
    Rule("trainer.limit_*_batches", _fraction_or_count, "Lightning: fraction, or batches"),
    Rule("trainer.gradient_clip_val", _real(0.0), "Lightning: clip norm or value >= 0"),
    Rule("trainer.accumulate_grad_batches", _int(1), "Lightning Trainer"),
    Rule("trainer.log_every_n_steps", _int(1), "Lightning Trainer"),
    Rule("trainer.num_sanity_val_steps", _int(-1), "Lightning: -1 runs every batch"),
    Rule("trainer.precision", _precision, "Lightning's precision values; auto: blindkit.precision"),
    Rule("model.*omega", _real(0.0), _LOSS),
    Rule("model.*gamma_q", _real(0.0), _LOSS),
    Rule("model.*gamma_o", _real(0.0), _LOSS),
    Rule(
        "model.*gradient_clip_norm",
        _real(0.0, open_low=True),
        "tasks.base: clip the gradient norm at this value (null disables it)",
    ),
    Rule("model.*omega_warmup", _real(0.0, 1.0, open_high=True), "tasks.blind: a fraction"),
    Rule("model.*omega_ramp", _real(0.0, 1.0), "tasks.blind: a fraction"),
    Rule("model.*balance_every", _int(1), "tasks.blind: steps between measurements"),
    Rule("model.*balance_max", _real(0.0, open_low=True), "tasks.blind: the largest scale"),
    Rule("model.*grid_size", _int(0), "tasks.base: images per row (0 disables the grid)"),
    Rule("*net.init_args.num_codes", _pair_or_one(_int(1), "must be an int >= 1 or a pair"), _NET),
    Rule(
        "*net.init_args.decay",
        _real(0.0, 1.0, open_low=True, open_high=True),
        "VQVAE2 / quantizer: the EMA decay of the codebooks is in (0, 1)",
    ),
    Rule("*net.init_args.beta", _real(0.0), _NET),
    Rule("*net.init_args.dead_code_threshold", _real(0.0), _NET),
    Rule("*net.init_args.in_channels", _int(1), _NET),
    Rule("*net.init_args.channels", _int(1), _NET),
    Rule("*net.init_args.res_channels", _int(1), _NET),
    Rule("*net.init_args.embed_dim", _int(1), _NET),
    Rule("*net.init_args.res_blocks", _int(0), _NET),
    Rule("*optimizer.init_args.lr", _real(0.0), _OPT),
    Rule("*optimizer.init_args.weight_decay", _real(0.0), _OPT),
    Rule("*optimizer.init_args.eps", _real(0.0), _OPT),
    Rule("*optimizer.init_args.momentum", _real(0.0), _OPT),
    Rule("*optimizer.init_args.betas", _betas, _OPT),
    Rule("data.*batch_size", _int(1), "data.datamodule: batch_size >= 1"),
    Rule("data.*num_workers", _int(0), "torch DataLoader: workers >= 0"),
    Rule(
        "data.*image_size",
        _pair_or_one(_multiple_of_8, "must be an int >= 8, divisible by 8, or a pair of them"),
        "data.datamodule: positive and divisible by 8",
    ),
    Rule("data.init_args.size", _multiple_of_8, "data.synthetic: divisible by 8"),
    Rule("data.*natural_ratio", _real(0.0), "data.datamodule: natural_ratio >= 0"),
    Rule("data.*max_class_images", _int(1), "data.datamodule: >= 1 or null"),
    Rule("data.init_args.seed", _seed, "NumPy seeds are ints in [0, 2**32 - 1]"),
)


def rules_markdown() -> str:
    """:data:`RULES` as a Markdown table (key pattern, rule, reason), for the docs."""
    rows = ["| key | rule | why |", "| --- | --- | --- |"]
    for rule in RULES:
        must = _RULE_TEXT.get(rule.pattern) or _describe(rule.check)
        rows.append(f"| `{rule.pattern}` | {must} | {rule.reason} |")
    return "\n".join(rows)


def _describe(check: Check) -> str:
    """What ``check`` asks, read from its refusal of a value far out of range."""
    for probe in (-(10**30), 10**30, 0.5, [1.0, 2.0, 3.0]):
        problem = check(probe)
        if problem and "(" in problem:
            return problem[problem.index("(") + 1 : problem.rindex(")")]
    return "see the reason"


#: Rules whose text a probe cannot read.
_RULE_TEXT = {
    "seed_everything": "an int in [0, 4294967295], or true",
    "trainer.precision": "one of Lightning's precision values, or auto",
    "data.init_args.seed": "an int in [0, 4294967295]",
}


def _strip(key: str) -> str:
    """``model.init_args.net.init_args.channels`` -> ``model.net.channels`` (flag shorthand)."""
    return re.sub(r"\.init_args(?=\.|$)|\.dict_kwargs(?=\.|$)", "", key)


def _lookup(node: Any, key: str) -> bool:
    """Whether ``key`` (dotted, ``[i]`` indices) is set in ``node``."""
    for part in re.findall(r"[^.\[\]]+|\[\d+\]", key):
        if part.startswith("[") and isinstance(node, list):
            i = int(part[1:-1])
            if i >= len(node):
                return False
            node = node[i]
        elif isinstance(node, Mapping) and part in node:
            node = node[part]
        else:
            return False
    return True


@dataclass(frozen=True)
class Origins:
    """Where each value of a composed configuration came from.

    Attributes:
        parts: each recipe's (or override's) content, in the order they were applied.
        names: their names (a file, a shipped recipe, ``overrides``), as long as ``parts``.
        args: the command-line arguments applied last (``--model.init_args.omega``, ``-1``).
    """

    parts: Sequence[Mapping[str, Any]] = ()
    names: Sequence[str] = ()
    args: Sequence[str] = ()

    def flag(self, key: str) -> str | None:
        """The last command-line flag that set ``key`` (or a section holding it)."""
        wanted = _strip(key)
        found = None
        for arg in self.args:
            if not arg.startswith("--"):
                continue
            flag = arg.partition("=")[0]
            name = _strip(flag[2:])
            if name and (wanted == name or wanted.startswith(name + ".")):
                found = flag
        return found

    def of(self, key: str) -> str:
        """``--FLAG``, a recipe's name, or ``the default``."""
        flag = self.flag(key)
        if flag is not None:
            return flag
        for part, name in reversed(list(zip(self.parts, self.names, strict=False))):
            if _lookup(part, key):
                return name or "the recipe"
        return "the default"


def _walk(node: Any, where: str, seen: set[int]) -> Iterator[tuple[str, Any]]:
    if isinstance(node, (Mapping, list)):
        if id(node) in seen:  # a node shared through YAML aliases: walked once
            return
        seen.add(id(node))
    if isinstance(node, Mapping):
        for k, v in node.items():
            yield from _walk(v, f"{where}.{k}" if where else str(k), seen)
    elif isinstance(node, list) and not (node and all(_number(x) for x in node)):
        for i, v in enumerate(node):
            yield from _walk(v, f"{where}[{i}]", seen)
    else:
        yield where, node


def _nan(value: Any) -> bool:
    items = value if isinstance(value, list) else [value]
    return any(isinstance(x, float) and math.isnan(x) for x in items)


def _sentence(value: Any, problem: str) -> str:
    shown = shown_value(value)
    return f"{problem}, got {shown}" if problem.startswith("must") else f"{shown} {problem}"


def check_values(config: Mapping[str, Any], origins: Origins) -> None:
    """Refuse the first value of ``config`` that breaks its rule in :data:`RULES`, or a NaN.

    Args:
        config: the composed configuration (a merged recipe, or the parser's config as a dict).
        origins: where each value came from, for the message.

    Raises:
        ValueRefused: ``ORIGIN: KEY: VALUE is out of range (must be ...) (from ORIGIN)``; a value
            from a flag is named by its flag (``--trainer.max_steps: ...``).
    """
    for key, value in _walk(config, "", set()):
        problem = None
        for rule in RULES:
            if fnmatch.fnmatchcase(key, rule.pattern):
                problem = rule.check(value)
                break
        if problem is None and _nan(value):
            problem = "must be a finite number"
        if problem is None:
            continue
        origin = origins.of(key)
        if origin.startswith("--"):
            head = f"--{key}"
        elif origin == "the default":
            head = key
        else:
            head = f"{origin}: {key}"
        raise ValueRefused(f"{head}: {_sentence(value, problem)} (from {origin})")
