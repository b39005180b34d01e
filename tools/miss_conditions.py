#!/usr/bin/env python3
"""Where a detector's misses are: recall at IoU 0.5 by the conditions of each frame.

Reads a full-frame dataset (DIR/annotations.json, DIR/images/, as `drogue synth
--full-frame` writes it) and the records of `drogue detect --data DIR --json` on it, and
prints recall at IoU 0.5 by the rim's contrast in the image, by glare and low light
(`conditions` of the synthetic truth), and by the rim's size in pixels. Frames that
`drogue detect` leaves out of its scores (wholly hidden or blank drogues) are left out
here too, so the totals are the summary's.

The rim's contrast is measured on the true rim ellipse (`ellipses.outer`): the median,
over 64 points round it, of the absolute grey difference between the pixel at 0.85 of
the ellipse and the one at 1.15. Under about 4 grey levels the rim cannot be seen: the
canopy has clipped to the sky's white or sunk into the tanker's grey.

    python3 -m venv .venv && .venv/bin/pip install numpy pillow
    drogue detect --data data/det/hard_802 --json > hard_802.jsonl
    .venv/bin/python tools/miss_conditions.py data/det/hard_802 hard_802.jsonl
"""
import json
import math
import pathlib
import sys

import numpy as np
from PIL import Image


def rim_contrast(image, outer):
    """Median absolute grey step across the rim ellipse `outer` (None: off the image)."""
    cx, cy = outer["centre"]
    a, b = outer["semi_major"], outer["semi_minor"]
    t = math.radians(outer["angle_deg"])
    h, w = image.shape
    steps = []
    for k in range(64):
        phi = 2 * math.pi * k / 64

        def at(scale):
            u, v = scale * a * math.cos(phi), scale * b * math.sin(phi)
            x = round(cx + math.cos(t) * u - math.sin(t) * v)
            y = round(cy + math.sin(t) * u + math.cos(t) * v)
            return image[y, x] if 0 <= x < w and 0 <= y < h else None

        inside, outside = at(0.85), at(1.15)
        if inside is not None and outside is not None:
            steps.append(abs(float(inside) - float(outside)))
    return float(np.median(steps)) if steps else None


def main(argv):
    if len(argv) != 3:
        sys.exit(f"usage: {argv[0]} DATASET_DIR DETECT_RECORDS.jsonl")
    data, records_file = pathlib.Path(argv[1]), pathlib.Path(argv[2])
    coco = json.loads((data / "annotations.json").read_text())
    images = {i["id"]: i for i in coco["images"]}
    records = {}
    for n, line in enumerate(records_file.read_text().splitlines(), 1):
        try:
            r = json.loads(line)
        except json.JSONDecodeError as e:
            sys.exit(f"{records_file}:{n}: not a JSON record: {e}")
        if "image_id" in r:
            records[r["image_id"]] = r
    rows = []
    for a in coco["annotations"]:
        r = records.get(a["image_id"])
        if r is None:
            sys.exit(f"{records_file}: no record for image {a['image_id']} of {data}")
        if r.get("hidden") or r.get("blank") or "error" in r:
            continue
        if "outer" not in a.get("ellipses", {}) or "conditions" not in a:
            sys.exit(f"{data}: annotation {a['id']} has no synthetic truth (ellipses, conditions)")
        image = np.array(Image.open(data / images[a["image_id"]]["file_name"]).convert("L"))
        c = a["conditions"]
        found = r.get("iou") is not None and r["iou"] >= 0.5
        rows.append((rim_contrast(image, a["ellipses"]["outer"]), c["glare"], c["low_light"],
                     c["rim_diameter_px"], found))

    def line(name, chosen):
        n, hits = len(chosen), sum(1 for x in chosen if x[4])
        recall = f"{100 * hits / n:5.1f} %" if n else "-"
        print(f"{name:<22} {n:>7} {recall:>10} {n - hits:>7}")

    print(f"{'':<22} {'drogues':>7} {'recall@0.5':>10} {'missed':>7}")
    line("all", rows)
    for low, high in [(0, 4), (4, 8), (8, 16), (16, 32), (32, 256)]:
        line(f"rim contrast {low}-{high}", [x for x in rows if x[0] is not None and low <= x[0] < high])
    line("glare", [x for x in rows if x[1]])
    line("no glare", [x for x in rows if not x[1]])
    line("low light", [x for x in rows if x[2]])
    for low, high in [(0, 26), (26, 40), (40, 64), (64, 100000)]:
        line(f"rim {low}-{high} px" if high < 100000 else f"rim {low}+ px", [x for x in rows if low <= x[3] < high])


if __name__ == "__main__":
    main(sys.argv)
