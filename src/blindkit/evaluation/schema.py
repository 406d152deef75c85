"""The schema of ``metrics.json``, as a JSON Schema dict, and a small validator for it.

:data:`METRICS_SCHEMA` is standard JSON Schema (draft 2020-12 keywords); any validator reads
it. ``jsonschema`` is not a dependency, so :func:`validate` implements the subset the schema
uses: ``type`` (one or a list), ``properties``, ``required``, ``additionalProperties``
(boolean or schema), ``items``, ``enum``, ``const``, ``minimum``, ``maximum``,
``minItems``/``maxItems`` and ``$ref`` to ``#/$defs/...``.
"""

from __future__ import annotations

import math
from typing import Any

from blindkit.errors import BlindkitError

__all__ = ["METRICS_SCHEMA", "METRICS_VERSION", "SchemaError", "validate"]

METRICS_VERSION = 1

_NUM_OR_NULL = {"type": ["number", "null"]}
_FRACTION_OR_NULL = {"type": ["number", "null"], "minimum": 0, "maximum": 1}
_REGIONS = ("inside", "outside", "whole")


def _per_region(value: dict[str, Any]) -> dict[str, Any]:
    return {
        "type": "object",
        "properties": dict.fromkeys(_REGIONS, value),
        "required": list(_REGIONS),
        "additionalProperties": False,
    }


def _per_level(value: dict[str, Any]) -> dict[str, Any]:
    return {
        "type": "object",
        "properties": {"top": value, "bottom": value},
        "required": ["top", "bottom"],
        "additionalProperties": False,
    }


def _obj(props: dict[str, Any], required: list[str] | None = None) -> dict[str, Any]:
    return {
        "type": "object",
        "properties": props,
        "required": list(props) if required is None else required,
        "additionalProperties": False,
    }


_COUNT = {"type": "integer", "minimum": 0}

#: The fields of a probe's result (``ProbeResult.as_dict()`` plus ``note``).
_PROBE_FIELDS: dict[str, Any] = {
    "accuracy": _FRACTION_OR_NULL,
    "ci_low": _FRACTION_OR_NULL,
    "ci_high": _FRACTION_OR_NULL,
    "confidence": {"type": "number", "minimum": 0, "maximum": 1},
    "correct": {"type": ["integer", "null"], "minimum": 0},
    "n_test": _COUNT,
    "n_train": _COUNT,
    "train_accuracy": _FRACTION_OR_NULL,
    "features": {"enum": ["mean-max", "flatten"]},
    "note": {"type": ["string", "null"]},
}

METRICS_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "blindkit evaluate metrics.json",
    "type": "object",
    "$defs": {
        "region_means": _obj(
            {
                "l1": _NUM_OR_NULL,
                "mse": _NUM_OR_NULL,
                "psnr": _NUM_OR_NULL,
                "n": _COUNT,
                "skipped": _COUNT,
            }
        ),
        "method": _obj(
            {
                "label": {"type": "string"},
                "uses_mask": {"type": "boolean"},
                "kind": {"enum": ["model", "baseline", "reference"]},
                "radius_px": {"type": "number", "exclusiveMinimum": 0},
            },
            required=["label", "uses_mask", "kind"],
        ),
        "probe": _obj(_PROBE_FIELDS),
        "spatial_probe": _obj(
            {**_PROBE_FIELDS, "features": {"const": "spatial"}, "epochs": _COUNT}
        ),
        "leakage": _obj(
            {
                "latent_abs_diff": _per_level(_per_region(_NUM_OR_NULL)),
                "identical_codes": _per_level(_per_region(_FRACTION_OR_NULL)),
                "latent_abs_mean": _per_level(_NUM_OR_NULL),
                "latent_shift_ratio": _NUM_OR_NULL,
                "n_images": _COUNT,
                "skipped": _per_region(_COUNT),
                "probe": {"$ref": "#/$defs/probe"},
                "spatial_probe": {"$ref": "#/$defs/spatial_probe"},
            },
            # latent_shift_ratio and spatial_probe came later: files written before them
            # still validate
            required=[
                "latent_abs_diff",
                "identical_codes",
                "latent_abs_mean",
                "n_images",
                "skipped",
                "probe",
            ],
        ),
        "codebook_level": _obj(
            {
                "num_codes": {"type": "integer", "minimum": 1},
                "perplexity": {"type": "number", "minimum": 0},
                "usage": {"type": "number", "minimum": 0, "maximum": 1},
                "unused_codes": _COUNT,
                "dead_codes_ema": _COUNT,
                "codes_only_in_overlay": _COUNT,
            }
        ),
        "class": _obj(
            {
                "n_images": _COUNT,
                "images": {
                    "type": "object",
                    "additionalProperties": _per_region({"$ref": "#/$defs/region_means"}),
                },
                "leakage": {"type": "object", "additionalProperties": {"$ref": "#/$defs/leakage"}},
                "summary": _obj(
                    {
                        "psnr_inside_model": _NUM_OR_NULL,
                        "psnr_inside_telea": _NUM_OR_NULL,
                        "model_minus_telea_psnr_db": _NUM_OR_NULL,
                        "model_beats_telea": {"type": ["boolean", "null"]},
                    }
                ),
            }
        ),
    },
    "properties": {
        "blindkit_metrics": {"const": METRICS_VERSION},
        "created": {"type": "string"},
        "machine": {"type": "string"},
        "checkpoint": {"type": "string"},
        "baseline_checkpoint": {"type": ["string", "null"]},
        "data": _obj(
            {
                "source": {"enum": ["overlay_set", "recipe"]},
                "path": {"type": "string"},
                "size": {
                    "type": "array",
                    "items": {"type": "integer"},
                    "minItems": 2,
                    "maxItems": 2,
                },
                "n_images": _COUNT,
            }
        ),
        "data_range": {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2},
        "psnr_cap_db": {"type": "number"},
        "min_mask_area": {"type": "number", "minimum": 0},
        "methods": {"type": "object", "additionalProperties": {"$ref": "#/$defs/method"}},
        "classes": {"type": "object", "additionalProperties": {"$ref": "#/$defs/class"}},
        "codebook": {
            "type": "object",
            "additionalProperties": _per_level({"$ref": "#/$defs/codebook_level"}),
        },
    },
    "required": [
        "blindkit_metrics",
        "created",
        "machine",
        "checkpoint",
        "baseline_checkpoint",
        "data",
        "data_range",
        "psnr_cap_db",
        "min_mask_area",
        "methods",
        "classes",
        "codebook",
    ],
    "additionalProperties": False,
}


class SchemaError(BlindkitError, ValueError):
    """An instance does not follow the schema; the message names the JSON path."""


_TYPES: dict[str, tuple[type, ...]] = {
    "object": (dict,),
    "array": (list, tuple),
    "string": (str,),
    "boolean": (bool,),
    "null": (type(None),),
    "integer": (int,),
    "number": (int, float),
}


def _is_type(value: Any, name: str) -> bool:
    if name in ("integer", "number") and isinstance(value, bool):
        return False
    return isinstance(value, _TYPES[name])


def _resolve(schema: dict[str, Any], root: dict[str, Any]) -> dict[str, Any]:
    ref = schema.get("$ref")
    if ref is None:
        return schema
    prefix = "#/$defs/"
    if not ref.startswith(prefix) or ref[len(prefix) :] not in root.get("$defs", {}):
        raise SchemaError(f"unsupported or unknown $ref {ref!r}")
    return _resolve(root["$defs"][ref[len(prefix) :]], root)


def validate(instance: Any, schema: dict[str, Any] | None = None) -> None:
    """Check ``instance`` against ``schema`` (default :data:`METRICS_SCHEMA`).

    Raises:
        SchemaError: the first violation, with its path (``$.classes.car.images``).
    """
    root = METRICS_SCHEMA if schema is None else schema
    _validate(instance, root, root, "$")


def _validate(value: Any, schema: dict[str, Any], root: dict[str, Any], path: str) -> None:
    schema = _resolve(schema, root)
    if "const" in schema and value != schema["const"]:
        raise SchemaError(f"{path}: expected {schema['const']!r}, got {value!r}")
    if "enum" in schema and value not in schema["enum"]:
        raise SchemaError(f"{path}: {value!r} is not one of {schema['enum']}")
    if "type" in schema:
        types = [schema["type"]] if isinstance(schema["type"], str) else schema["type"]
        if not any(_is_type(value, t) for t in types):
            raise SchemaError(f"{path}: expected {' or '.join(types)}, got {type(value).__name__}")
    if _is_type(value, "number"):
        if not math.isfinite(value):
            raise SchemaError(f"{path}: {value} is not finite (JSON holds finite numbers only)")
        if "minimum" in schema and value < schema["minimum"]:
            raise SchemaError(f"{path}: {value} is below the minimum {schema['minimum']}")
        if "maximum" in schema and value > schema["maximum"]:
            raise SchemaError(f"{path}: {value} is above the maximum {schema['maximum']}")
    if isinstance(value, dict):
        props = schema.get("properties", {})
        for key in schema.get("required", []):
            if key not in value:
                raise SchemaError(f"{path}: missing required key {key!r}")
        extra = schema.get("additionalProperties", True)
        for key, item in value.items():
            if not isinstance(key, str):
                raise SchemaError(f"{path}: key {key!r} is not a string")
            if key in props:
                _validate(item, props[key], root, f"{path}.{key}")
            elif extra is False:
                raise SchemaError(f"{path}: unexpected key {key!r}")
            elif isinstance(extra, dict):
                _validate(item, extra, root, f"{path}.{key}")
    if isinstance(value, (list, tuple)):
        if "minItems" in schema and len(value) < schema["minItems"]:
            raise SchemaError(
                f"{path}: needs at least {schema['minItems']} items, got {len(value)}"
            )
        if "maxItems" in schema and len(value) > schema["maxItems"]:
            raise SchemaError(
                f"{path}: allows at most {schema['maxItems']} items, got {len(value)}"
            )
        if "items" in schema:
            for i, item in enumerate(value):
                _validate(item, schema["items"], root, f"{path}[{i}]")
