"""Train the tip/tail EndNet shipped as magsuture/data/endnet.npz (make endnet).

Usage: python scripts/train_endnet.py OUT.npz LABELS.h5... [--steps N] [--seed S]
The videos lie beside their labels (VIDEO.labels.h5 -> VIDEO.mp4). Only training-look
recordings belong here (datasets/sim-train.yaml): evaluation and held-out clips measure it.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import torch

from magsuture.formats.common import atomic_path
from magsuture.formats.labels import read_labels
from magsuture.localize.rescue.polarity import labelled_end_patches
from magsuture.nn.endnet import train_endnet
from magsuture.video import VideoFileSource


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("out")
    p.add_argument("labels", nargs="+")
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    torch.set_num_threads(1)  # a net this small only loses to a second thread's hand-offs
    rng = np.random.default_rng(args.seed)
    xs, ys = [], []
    for n, path in enumerate(sorted(args.labels)):
        labels = read_labels(path)
        video = str(path).removesuffix(".labels.h5") + ".mp4"
        with VideoFileSource(video) as v:
            x, y = labelled_end_patches(((f.index, f.image) for f in v), labels, rng)
        xs.append(x)
        ys.append(y)
        print(f"\r{n + 1}/{len(args.labels)} videos, {sum(map(len, ys))} patches", end="", file=sys.stderr)
    print(file=sys.stderr)
    x, y = np.concatenate(xs), np.concatenate(ys)
    net = train_endnet(x, y, steps=args.steps, seed=args.seed,
                       progress=lambda s, l: print(f"step {s}: loss {l:.3f}", file=sys.stderr))
    with atomic_path(args.out) as tmp, open(tmp, "wb") as f:  # never a half-written file under the shipped name
        # Arrays, read without torch (magsuture.localize.rescue.polarity.load_endnet).
        np.savez(f, **{k: v.detach().numpy() for k, v in net.state_dict().items()})
    print(f"wrote {args.out} ({len(y)} patches: {np.mean(y == 1):.2f} tips, {np.mean(y == 0):.2f} tails, {np.mean(y == 0.5):.2f} no end)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
