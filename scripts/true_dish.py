"""Write each clip's true dish (from its labels) beside its video, as msx calibrate-dish would: VIDEO stem + .dish.yaml.

For scoring a localizer alone on a rendered set (make eval-shift, make rank): the labels of a rendered
clip hold the dish it was drawn with, so dish calibration's own errors stay out of the score.

Usage: python scripts/true_dish.py DIR [DIR ...]
"""

from __future__ import annotations

import sys
from pathlib import Path

from magsuture.formats.dish import write_dish
from magsuture.formats.labels import read_labels


def main(folders: list[str]) -> int:
    if not folders:
        print(__doc__.strip().splitlines()[-1], file=sys.stderr)
        return 2
    for folder in map(Path, folders):
        labels = sorted(folder.glob("*.labels.h5"))
        if not labels:
            print(f"{folder}: no *.labels.h5 files; expected a rendered set (msx simulate dataset)", file=sys.stderr)
            return 1
        for path in labels:
            dish = read_labels(path).dish
            if dish is None:
                print(f"{path}: holds no dish; expected the labels of a rendered clip", file=sys.stderr)
                return 1
            write_dish(path.with_name(path.name.removesuffix(".labels.h5") + ".dish.yaml"), dish, source=f"true dish from {path.name}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
