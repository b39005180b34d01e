#!/usr/bin/env python3
"""Regenerate crates/drogue-geometry/tests/fixtures/opencv_fit_ellipse_direct.json.

The fixture holds point sets and what OpenCV's `cv2.fitEllipseDirect` (Halir-Flusser)
returns for them, so that the Rust direct fit can be checked against OpenCV without
OpenCV installed. The points are stored exactly as OpenCV received them (float32).

    python3 -m venv .venv && .venv/bin/pip install opencv-python-headless numpy
    .venv/bin/python tools/opencv_ellipse_fixture.py

OpenCV returns ((cx, cy), (w, h), angle_deg): FULL axis lengths, and the angle of the
`w` axis, which is not always the major one. The raw values are stored; the Rust test
converts them.
"""
import json
import pathlib

import cv2
import numpy as np

SEED = 20261212
OUT = pathlib.Path(__file__).resolve().parent.parent / (
    "crates/drogue-geometry/tests/fixtures/opencv_fit_ellipse_direct.json"
)


def ellipse_points(cx, cy, a, b, angle, n, start, span, noise, rng):
    t = start + span * np.arange(n) / n
    x, y = a * np.cos(t), b * np.sin(t)
    c, s = np.cos(angle), np.sin(angle)
    pts = np.stack([cx + c * x - s * y, cy + s * x + c * y], axis=1)
    return pts + rng.normal(0.0, noise, pts.shape)


def main():
    rng = np.random.default_rng(SEED)
    cases = []
    # name, cx, cy, a, b, angle, n, start, span, noise
    specs = [
        ("hub-16-clean", 640.0, 480.0, 40.0, 25.0, 0.3, 16, 0.0, 2 * np.pi, 0.0),
        ("hub-16-noisy", 700.5, 400.25, 30.0, 22.0, -0.8, 16, 0.1, 2 * np.pi, 0.5),
        ("rim-32-noisy", 500.0, 350.0, 110.0, 80.0, 1.2, 32, 0.0, 2 * np.pi, 0.5),
        ("rim-32-near-circle", 640.0, 480.0, 75.0, 74.8, 0.0, 32, 0.0, 2 * np.pi, 0.3),
        ("small-16", 100.0, 900.0, 6.0, 4.0, 2.0, 16, 0.0, 2 * np.pi, 0.2),
        ("partial-arc", 320.0, 240.0, 60.0, 35.0, -0.4, 12, 0.5, 3.5, 0.3),
        ("flat", 800.0, 200.0, 150.0, 20.0, 0.05, 32, 0.0, 2 * np.pi, 0.5),
        ("large-noise", 640.0, 480.0, 200.0, 150.0, 0.9, 32, 0.0, 2 * np.pi, 3.0),
    ]
    for _ in range(8):
        a = rng.uniform(8.0, 250.0)
        specs.append((
            f"random-{len(specs)}", rng.uniform(100, 1180), rng.uniform(100, 860), a,
            a * rng.uniform(0.3, 0.98), rng.uniform(-np.pi, np.pi), int(rng.choice([16, 32])),
            rng.uniform(0, 2 * np.pi), 2 * np.pi, rng.uniform(0.0, 1.0),
        ))
    for name, cx, cy, a, b, angle, n, start, span, noise in specs:
        pts = ellipse_points(cx, cy, a, b, angle, n, start, span, noise, rng).astype(np.float32)
        (ocx, ocy), (w, h), angle_deg = cv2.fitEllipseDirect(pts)
        cases.append({
            "name": name,
            "points": [[float(x), float(y)] for x, y in pts],
            "opencv": {"center": [ocx, ocy], "size": [w, h], "angle_deg": angle_deg},
        })
    doc = {
        "generator": "tools/opencv_ellipse_fixture.py",
        "opencv_version": cv2.__version__,
        "numpy_version": np.__version__,
        "seed": SEED,
        "cases": cases,
    }
    OUT.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {len(cases)} cases to {OUT}")


if __name__ == "__main__":
    main()
