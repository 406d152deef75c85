"""The headline figures and ``report.md`` of ``blindkit experiment quickstart``.

``report.md`` is a short account of the run (data, recipe, timings, the headline table) followed
by the full report of :func:`blindkit.evaluation.evaluate` on the fixed overlay set, its headings
moved one level down. The evaluation on the held-out rendered pairs has its own report in
``rendered/report.md``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from blindkit.evaluation.runner import machine_description

__all__ = [
    "format_probe",
    "headline",
    "print_headline",
    "render_quickstart_report",
    "write_quickstart_report",
]

CLASS = "car"


def headline(metrics: dict[str, Any], class_name: str = CLASS) -> dict[str, Any]:
    """The figures the quickstart prints, from an :func:`~blindkit.evaluation.evaluate` dict.

    Returns:
        ``n_images``; PSNR inside M (dB) of the blind model (no mask), Telea and Navier-Stokes
        (given M), the non-blind VQ-VAE (no mask) and identity; PSNR outside M of the blind and
        the non-blind model (what blinding costs the rest of the image); blind - Telea
        and whether it is positive; the probe's held-out accuracy and 95% Wilson interval for
        each network (``None`` where the probe was not trained).

    Raises:
        KeyError: the metrics have no such class.
    """
    c = metrics["classes"][class_name]
    inside = {k: v["inside"]["psnr"] for k, v in c["images"].items()}
    outside = {k: v["outside"]["psnr"] for k, v in c["images"].items() if "outside" in v}
    probes = {k: v["probe"] for k, v in c["leakage"].items()}

    def probe(key: str) -> dict[str, float] | None:
        p = probes.get(key)
        if p is None or p["accuracy"] is None:
            return None
        return {"accuracy": p["accuracy"], "ci_low": p["ci_low"], "ci_high": p["ci_high"]}

    s = c["summary"]
    return {
        "n_images": c["n_images"],
        "psnr_blind": inside["model"],
        "psnr_telea": inside["telea"],
        "psnr_navier_stokes": inside["navier_stokes"],
        "psnr_nonblind": inside.get("vqvae_baseline"),
        "psnr_reference": inside.get("telea_vqvae"),
        "psnr_identity": inside["identity"],
        "psnr_outside_blind": outside.get("model"),
        "psnr_outside_nonblind": outside.get("vqvae_baseline"),
        "blind_minus_telea": s["model_minus_telea_psnr_db"],
        "blind_beats_telea": s["model_beats_telea"],
        "probe_blind": probe("model"),
        "probe_nonblind": probe("vqvae_baseline"),
    }


def format_probe(p: dict[str, float] | None) -> str:
    """``"55.0% (95% CI 40.1-69.3%)"``, or ``"n/a"``."""
    if p is None:
        return "n/a"
    return f"{100 * p['accuracy']:.1f}% (95% CI {100 * p['ci_low']:.1f}-{100 * p['ci_high']:.1f}%)"


def _db(v: float | None, signed: bool = False) -> str:
    return "n/a" if v is None else (f"{v:+.2f}" if signed else f"{v:.2f}")


def _headline_rows(title: str, h: dict[str, Any]) -> list[str]:
    return [
        f"| {title} ({h['n_images']} images) | {_db(h['psnr_blind'])} | {_db(h['psnr_telea'])} | "
        f"{_db(h['psnr_navier_stokes'])} | {_db(h['psnr_nonblind'])} | "
        f"{_db(h.get('psnr_reference'))} | {_db(h['psnr_identity'])} | {format_probe(h['probe_blind'])} | "
        f"{format_probe(h['probe_nonblind'])} |"
    ]


def render_quickstart_report(summary: dict[str, Any], evaluation_report: str) -> str:
    """The Markdown of ``report.md``: the run, the headline, then the evaluation report."""
    p, t, steps = summary["preset"], summary["timings_s"], summary["steps"]
    h, r = summary["headline"], summary["rendered_headline"]
    verdict = "beats" if h["blind_beats_telea"] else "does not beat"
    lines = [
        "# blindkit quickstart: a car-blind encoder on the car-park simulator",
        "",
        f"Made by `blindkit experiment quickstart --preset {p['name']}` on {summary['date']}, "
        f"{machine_description()}, {summary['threads']} torch thread(s).",
        "",
        "## What ran",
        "",
        f"1. **Data** ({t['data']:.0f} s): the car-park simulator rendered {p['pretrain_pairs']} "
        f"pretraining views at {p['size']} px ({p['floors']} floors, {p['pretrain_days']} days), "
        "each without and with its parked cars, plus COCO instances of the cars; and a held-out "
        f"split of {p['eval_pairs']} views from another seed (other cars, light, lamps).",
        f"2. **Training** through `blindkit fit --config quickstart` with "
        f"{', '.join(f'`{c}`' for c in summary['configs'])}: the pretraining split read by the "
        "`coco` source (car cut-outs and natural frames from the frames with cars, backgrounds "
        f"from the car-free frames). Car-blind `BlindTask` ({steps['blind']} steps, "
        f"{t['train_blind']:.0f} s), then the non-blind `VQVAETask` trained identically with "
        f"`--model vqvae` ({steps['nonblind']} steps, {t['train_nonblind']:.0f} s).",
        f"3. **Overlay set** ({t['overlay_set']:.0f} s): {summary['overlay_set_images']} fixed "
        f"samples from the held-out split only, one pasted car each (`{summary['overlay_set']}`).",
        f"4. **Evaluation** ({t['evaluate']:.0f} s) against identity, OpenCV Telea and "
        "Navier-Stokes given the mask, and the non-blind VQ-VAE; on the overlay set (below) and on "
        "the held-out rendered pairs, where the cars are rendered in the scene and M is every "
        "car pixel ([rendered/report.md](rendered/report.md)).",
        "",
        f"Total {t['total']:.0f} s wall clock, {t['cpu']:.0f} s of CPU time (the process's user "
        "plus system time: about the wall clock on a free core with one torch thread).",
        "",
        "## Headline",
        "",
        f"On the overlay set the blind model **without** a mask {verdict} Telea **with** the mask "
        f"inside M: {_db(h['psnr_blind'])} dB vs {_db(h['psnr_telea'])} dB "
        f"({_db(h['blind_minus_telea'], signed=True)} dB).",
        "",
        "PSNR inside M (dB; images in [0, 1]); probe: held-out accuracy of a linear probe telling "
        "e_c from e_c' (50% = blind).",
        "",
        "| Evaluation set | Blind *(No Mask)* | Telea *(Mask)* | Navier-Stokes *(Mask)* | "
        "Non-blind *(No Mask)* | Telea, then non-blind *(Mask)* | Identity | probe, blind | "
        "probe, non-blind |",
        "|---|---:|---:|---:|---:|---:|---:|---|---|",
        *_headline_rows("overlay set, pasted cars", h),
        *_headline_rows("rendered pairs, cars in the scene", r),
        "",
    ]
    body = [("#" + ln if ln.startswith("#") else ln) for ln in evaluation_report.splitlines()]
    if body and body[0].startswith("## "):
        body[0] = "## Blindness report on the overlay set"
    return "\n".join(lines + body).rstrip() + "\n"


def write_quickstart_report(out: Path, summary: dict[str, Any]) -> Path:
    """Rewrite ``out/report.md`` (written by ``evaluate``) with the quickstart's account first."""
    path = out / "report.md"
    path.write_text(render_quickstart_report(summary, path.read_text()))
    return path


def print_headline(summary: dict[str, Any], out: Path) -> None:
    """Print the headline figures of both evaluation sets and where the report is."""
    for title, key in (
        ("held-out overlay set (pasted cars)", "headline"),
        ("held-out rendered pairs (cars in the scene)", "rendered_headline"),
    ):
        h = summary[key]
        print(f"\ncar, {title}, {h['n_images']} images: PSNR inside M (dB)")
        diff = h["blind_minus_telea"]
        print(f"  blind VQ-VAE-2, no mask   {_db(h['psnr_blind']):>6}")
        print(f"  OpenCV Telea, given M     {_db(h['psnr_telea']):>6}")
        print(f"  non-blind VQ-VAE, no mask {_db(h['psnr_nonblind']):>6}")
        if h.get("psnr_reference") is not None:  # a blind encoder as good as Telea
            print(f"  Telea, then non-blind     {_db(h['psnr_reference']):>6}")
        print(
            f"  blind minus Telea         {'   n/a' if diff is None else f'{diff:+6.2f}'}  "
            f"({'beats' if h['blind_beats_telea'] else 'does not beat'} Telea)"
        )
        out_b, out_n = h.get("psnr_outside_blind"), h.get("psnr_outside_nonblind")
        if out_b is not None:
            cost = "" if out_n is None else f", {out_b - out_n:+.2f} against the non-blind"
            print(f"  outside M: blind {_db(out_b)}, non-blind {_db(out_n)} dB{cost}")
        print(
            f"  probe accuracy (50% = blind): blind {format_probe(h['probe_blind'])}, "
            f"non-blind {format_probe(h['probe_nonblind'])}"
        )
    t = summary["timings_s"]
    print(f"\ntotal {t['total']:.0f} s wall, {t['cpu']:.0f} s CPU; report: {out / 'report.md'}")
