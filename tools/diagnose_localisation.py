"""Why does a pose model not localise on the car park (issue 10, item 1)?

Trains PoseNet (from scratch, the ``small`` preset's network and learning rate) on one run's
frames and scores it on the training frames and on other runs, printing one JSON line per
setting: 6-DoF and 2-D median errors (m), median rotation error (degrees), the share of frames
on the right storey (height within half a storey) and the mean height error (m). Comparing
the training frames with the re-drive separates "cannot learn" from "memorises".

    blindkit data carpark --out /tmp/loc --size 64 --runs D1T1,D1T2 --cameras centre
        --spacing 1.0 --floor-cues   # (one line)
    python tools/diagnose_localisation.py /tmp/loc --epochs 25,100 --augment none,geo
    python tools/diagnose_localisation.py /tmp/loc --epochs 100 --augment geo --storey 0,1,10

``--encoder CKPT --head NAME,...`` trains pose heads on that frozen encoder instead of PoseNet
(the variants of :data:`HEADS`; ``base`` is the ``small`` preset's head), with the same
augmentation, storey term and schedule:

    python tools/diagnose_localisation.py runs/cp1/data/crossrun --epochs 100 --augment geo
        --storey 10 --encoder runs/cp1/encoders/nonblind.ckpt --head base,wide,resnet

``--telea test`` also scores each test run on its frames with every car inpainted by OpenCV's
Telea from the run's own car masks (``instances.json``), and prints the car sensitivity
between the first two inpainted runs: what a pose model fed no car pixel at all, by
mask-given inpainting, still moves when the cars change. ``--telea all`` trains on inpainted
frames too.

``--storey W`` trains with the storey term of ``PoseRegressionTask`` at weight W (0: none, the
paper's PoseNet; one storey logit per floor, the height anchored on the predicted storey).
"""

from __future__ import annotations

import argparse
import json
import os
import time

import lightning.pytorch as pl
import torch
from torch import nn

from blindkit.downstream import (
    PoseAugmentation,
    PoseFrames,
    PoseHead,
    PoseNetTask,
    PoseRegressionTask,
    ResidualPoseHead,
    ResNetBackbone,
    pose_errors,
)
from blindkit.experiments.carpark_presets import PRESETS
from blindkit.experiments.carpark_reference import car_masks, telea_frames
from blindkit.experiments.carpark_stages import car_sensitivity, fit_pose, predict
from blindkit.sim.carpark.layout import CarparkLayout

AUGMENT = {
    "none": None,
    "geo": {},
    "geo+col": {"color": 0.2},
}


def _head(name: str, c: int, p, storeys: int) -> nn.Module:
    if name == "base":
        return PoseHead(c, channels=p.head_channels, hidden=p.head_hidden, storeys=storeys)
    if name == "wide":
        return PoseHead(
            c, channels=2 * p.head_channels, convs=3, hidden=2 * p.head_hidden, storeys=storeys
        )
    if name == "resnet":
        return ResidualPoseHead(c, (64, 128), pool=1, hidden=p.posenet_hidden, storeys=storeys)
    if name == "resnet_s":
        return ResidualPoseHead(c, (32, 64), pool=1, hidden=p.posenet_hidden, storeys=storeys)
    if name == "resnet4":
        return ResidualPoseHead(c, (64, 128), pool=4, hidden=p.posenet_hidden, storeys=storeys)
    raise SystemExit(f"unknown head {name!r}; choose from {HEADS}")


HEADS = ("base", "wide", "resnet", "resnet_s", "resnet4")


def main() -> None:
    """Train and score one PoseNet per (augmentation, epochs) setting."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("root", help="a `blindkit data carpark` folder")
    ap.add_argument("--train", default="D1T2/centre")
    ap.add_argument(
        "--test",
        default="D1T1/centre",
        help="comma-separated runs to score on; with two renders of the same views (e.g. "
        "D1T1/centre,D1T3/centre) the car sensitivity between the first two is printed too",
    )
    ap.add_argument("--epochs", default="25,100", help="comma-separated")
    ap.add_argument("--augment", default="none,geo", help=f"comma-separated, from {list(AUGMENT)}")
    ap.add_argument("--storey", default="0", help="comma-separated storey-term weights (0: off)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--encoder", help="a VQ-VAE checkpoint: train heads on it, not PoseNet")
    ap.add_argument("--telea", choices=("off", "test", "all"), default="off")
    ap.add_argument("--lr", type=float, help="learning rate (default: the preset's pose_lr)")
    ap.add_argument("--head", default="base", help=f"comma-separated, from {list(HEADS)}")
    args = ap.parse_args()
    torch.set_num_threads(1)
    p = PRESETS["small"]
    train = PoseFrames(args.root, args.train)
    tests = {t: PoseFrames(args.root, t) for t in args.test.split(",")}
    if args.telea != "off":
        masks = {t: car_masks(ds) for t, ds in tests.items()}
        inpainted = {f"{t} (Telea)": telea_frames(ds, masks[t]) for t, ds in tests.items()}
        print(json.dumps({f"car_pixels {t}": round(float(m.mean()), 4) for t, m in masks.items()}))
        tests = {**tests, **inpainted}
        if args.telea == "all":
            train = telea_frames(train)
    half = 0.5 * CarparkLayout().floor_height
    storeys = int(train.poses["floor"].max()) + 1
    heads = args.head.split(",") if args.encoder else ["posenet"]
    settings = [
        (aug, int(e), float(w), h)
        for aug in args.augment.split(",")
        for e in args.epochs.split(",")
        for w in args.storey.split(",")
        for h in heads
    ]
    for aug, epochs, weight, head in settings:
        pl.seed_everything(args.seed, workers=True, verbose=False)
        kw = AUGMENT[aug]
        augment = None if kw is None else PoseAugmentation(**kw)
        k = storeys if weight > 0 else 0
        task: PoseRegressionTask
        if head == "posenet":
            task = PoseNetTask(
                ResNetBackbone(widths=p.posenet_widths),
                hidden=p.posenet_hidden,
                lr=p.pose_lr,
                lr_step=max(1, epochs // 3),
                augment=augment,
                storeys=k,
                storey_weight=weight if weight > 0 else 10.0,
            )
        else:
            task = PoseRegressionTask(
                args.encoder,
                _head(head, 2 * p.vq_embed_dim, p, k),
                lr=args.lr or p.pose_lr,
                lr_step=max(1, epochs // 3),
                augment=augment,
                storey_weight=weight if weight > 0 else 10.0,
            )
        t0 = time.perf_counter()
        task = fit_pose(task, train, epochs, p, args.seed)
        row: dict[str, object] = {
            "model": head,
            "augment": aug,
            "epochs": epochs,
            "lr": args.lr or p.pose_lr,
            "storey_weight": weight,
            "fit_s": round(time.perf_counter() - t0),
            "load": round(os.getloadavg()[0], 1),
        }
        for name, ds in (("train", train), *tests.items()):
            pt, pq, tt, tq, _ = predict(task, ds)
            s = pose_errors(pt, pq, tt, tq).summary()
            dz = (pt[:, 2] - tt[:, 2]).abs()
            row[name] = {
                "median_t": round(s["median_t"], 2),
                "median_t2d": round(s["median_t2d"], 2),
                "median_rot": round(s["median_rot"], 1),
                "storey": round(float((dz < half).float().mean()), 3),
                "z_mae": round(float(dz.mean()), 2),
            }
        pairs = {"car_sensitivity": list(tests.values())[:2]}
        if args.telea != "off":
            pairs["car_sensitivity_telea"] = [v for k, v in tests.items() if "(Telea)" in k][:2]
        for key, views in pairs.items():
            if len(views) == 2 and len(views[0]) == len(views[1]):
                try:
                    change = car_sensitivity(task, *views)
                    row[key] = {k: round(v, 2) for k, v in change.items()}
                except ValueError:  # not the same views: no sensitivity to report
                    pass
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
