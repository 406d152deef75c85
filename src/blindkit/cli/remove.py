"""``blindkit remove``: decode images through a blind model, without any mask."""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Sequence

from blindkit.cli.messages import report_write
from blindkit.cli.options import (
    add_no_progress,
    add_overwrite,
    command_parser,
    device,
    int_in_range,
)

#: Largest ``--size``: a 8192 px side already needs gigabytes of activations.
MAX_SIZE = 8192

#: ``--precision`` when not given: float32 (bf16 outputs fell below 40 dB PSNR of fp32's on
#: some images of trained checkpoints; see docs/benchmarks.md).
DEFAULT_PRECISION = "32"

__all__ = ["build_parser", "main", "size_option"]


def size_option(text: str) -> str | int:
    """``--size``: ``train``, ``native`` or a longer side in pixels (8 to :data:`MAX_SIZE`)."""
    if text in ("train", "native"):
        return text
    try:
        return int_in_range(8, MAX_SIZE)(text)
    except argparse.ArgumentTypeError as exc:
        raise argparse.ArgumentTypeError(f"{exc} (or 'train' or 'native')") from None


_TERMINATED: list[int] = []


def _interrupt(signum: int, frame: object) -> None:
    _TERMINATED.append(signum)
    # The DataLoader workers got the signal too; their loader's destructor would report it.
    sys.unraisablehook = lambda unraisable: None
    raise KeyboardInterrupt


def _interrupted(out: str, code: int) -> int:
    from blindkit.files import shown

    print(f"blindkit remove: interrupted; {shown(out)} is as it was", file=sys.stderr)
    return code


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``blindkit remove``."""
    p = command_parser(
        "remove",
        "Decode each image through the blind model with no mask (x -> D(E(x))) and write "
        "OUT/<stem>.png at the input's resolution. A directory argument means every image "
        "in it. Existing output files are refused unless --overwrite is given; results "
        "are written beside OUT first and moved in when all are done.",
    )
    p.add_argument("images", nargs="+", metavar="IMAGE", help="image files or directories")
    p.add_argument("--ckpt", required=True, help="blind checkpoint")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument(
        "--size",
        type=size_option,
        default="train",
        help=(
            "processing resolution: 'train' (default) resizes each image so that its longer "
            "side is the checkpoint's training size and resizes the result back; an integer "
            "does the same at that longer side; 'native' keeps the image's own resolution, "
            "edge-padded to a multiple of 8 and cropped back"
        ),
    )
    p.add_argument(
        "--batch-size",
        type=int_in_range(1, 4096),
        default=8,
        help="images of one processing size per network call under --precision bf16 (8); "
        "at 32 the network runs per image, so the files do not depend on the batching",
    )
    p.add_argument(
        "--workers",
        type=int_in_range(0, 64),
        default=2,
        help="processes that decode and threads that write (2; 0: all in one process)",
    )
    p.add_argument(
        "--precision",
        choices=("32", "bf16"),
        default=DEFAULT_PRECISION,
        help=f"network precision ({DEFAULT_PRECISION}); 32 writes the same files at any "
        "--batch-size and --workers; bf16 is faster on CPUs with AMX/AVX512-BF16 and on GPUs",
    )
    add_overwrite(p, "OUT/<stem>.png files that already exist")
    p.add_argument("--device", type=device, default="cpu", help="torch device (cpu)")
    add_no_progress(p)
    return p


def main(argv: Sequence[str]) -> int:
    """Entry of ``blindkit remove``; returns the exit status."""
    args = build_parser().parse_args(list(argv))
    from blindkit.checkpoint import (
        load_checkpoint,
        train_size,
        vqvae_from_checkpoint,
    )
    from blindkit.errors import BlindkitError
    from blindkit.evaluation.removal import plan_outputs
    from blindkit.evaluation.removal_batch import remove_objects
    from blindkit.files import shown, shown_text
    from blindkit.outputs import clean_stale

    previous = signal.signal(signal.SIGTERM, _interrupt)  # `kill`: clean up as on Ctrl-C
    try:
        clean_stale("blindkit remove", args.out)  # what a killed run left beside --out
        plan_outputs(args.images, args.out, args.overwrite)  # every path, before any work
        ckpt = load_checkpoint(args.ckpt, map_location=args.device)
        net = vqvae_from_checkpoint(ckpt, args.ckpt)
        size, where = args.size, ""
        if size == "train":
            trained = train_size(ckpt, args.ckpt)
            if trained is None:
                print(
                    f"blindkit remove: note: {shown(args.ckpt)} does not record its training size "
                    "(an older checkpoint); working at each image's own resolution as with "
                    "--size native (give --size N for the training size)",
                    file=sys.stderr,
                )
                size = "native"
            else:
                size, where = max(trained), " (at the training size, longer side "
                where += f"{max(trained)} px)"
        del ckpt
        written = remove_objects(
            net,
            args.images,
            args.out,
            size=None if size == "native" else int(size),
            device=args.device,
            progress=not args.no_progress,
            overwrite=args.overwrite,
            batch_size=args.batch_size,
            workers=args.workers,
            precision=args.precision,
        )
    except BlindkitError as exc:  # checkpoint, images, outputs: one line
        if _TERMINATED:  # a worker killed with us reads as an error; it is the signal
            return _interrupted(args.out, 143)
        print(f"blindkit remove: error: {shown_text(str(exc))}", file=sys.stderr)
        return 2
    except OSError as exc:  # an OS refusal no layer below named: the file and the reason
        return report_write("blindkit remove", exc, args.out)
    except KeyboardInterrupt:
        return _interrupted(args.out, 143 if _TERMINATED else 130)
    except RuntimeError:  # torch's "DataLoader worker killed" raised from its SIGCHLD handler
        if not _TERMINATED:
            raise
        return _interrupted(args.out, 143)
    finally:
        signal.signal(signal.SIGTERM, previous)
    print(f"wrote {len(written)} image(s) to {shown(args.out)}{where}")
    return 0
