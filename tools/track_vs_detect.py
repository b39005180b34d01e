#!/usr/bin/env python3
"""Tracking against detecting every frame afresh, on the same frames of one sequence.

    drogue track --data SEQ --json > track.jsonl
    drogue measure --data SEQ --detect --json > detect.jsonl
    tools/track_vs_detect.py track.jsonl detect.jsonl [--rim-out FRAME]

Prints, over the frames that per-frame detection measured, the mean, median and 95th
percentile relative error (section VI-B: the mean over X, Y, Z of |error| / true Z) of the
per-frame detection, of the tracker's raw measurement and of its filtered position, and
the same over all frames for the tracker (a lost frame counts as missing). With
--rim-out, the frames from that index on are reported apart as well (the rim leaving the
frame in a docking approach). Standard library only.
"""

import argparse
import json
import statistics
import sys


def relative(estimate, truth):
    return sum(abs(e - t) for e, t in zip(estimate, truth)) / 3.0 / truth[2]


def read_lines(path):
    with open(path, encoding="utf-8") as f:
        for number, line in enumerate(f, 1):
            line = line.strip()
            if line:
                try:
                    yield json.loads(line)
                except json.JSONDecodeError as e:
                    sys.exit(f"{path}:{number}: not JSON ({e})")


def quantile(values, q):
    if not values:
        return float("nan")
    s = sorted(values)
    k = (len(s) - 1) * q
    lo = int(k)
    hi = min(lo + 1, len(s) - 1)
    return s[lo] + (s[hi] - s[lo]) * (k - lo)


def describe(name, values, total):
    if not values:
        print(f"{name:<22} no frames")
        return
    print(
        f"{name:<22} {len(values):>4}/{total:<4} mean {100 * statistics.fmean(values):6.3f} %  "
        f"median {100 * statistics.median(values):6.3f} %  p95 {100 * quantile(values, 0.95):6.3f} %  "
        f"max {100 * max(values):6.3f} %"
    )


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("track")
    parser.add_argument("detect")
    parser.add_argument("--rim-out", type=int, default=None, metavar="FRAME")
    args = parser.parse_args()

    track = {}
    for r in read_lines(args.track):
        if "summary" in r:
            continue
        track[r["image_id"]] = r
    detect = {}
    for r in read_lines(args.detect):
        if "position" in r and "image_id" in r:
            detect[r["image_id"]] = r["position"]

    def report(title, ids):
        ids = [i for i in ids if track[i].get("truth_position")]
        if not ids:
            return
        print(title)
        both = [i for i in ids if i in detect]
        truth = {i: track[i]["truth_position"] for i in ids}
        describe("detect (per frame)", [relative(detect[i], truth[i]) for i in both], len(ids))
        raw = [relative(track[i]["raw_position"], truth[i]) for i in both if track[i]["raw_position"]]
        describe("track raw", raw, len(both))
        filt = [
            relative(track[i]["filtered_position"], truth[i])
            for i in both
            if track[i]["filtered_position"]
        ]
        describe("track filtered", filt, len(both))
        worse = sum(
            1
            for i in both
            if track[i]["filtered_position"]
            and relative(track[i]["filtered_position"], truth[i]) > relative(detect[i], truth[i])
        )
        print(f"{'filtered worse':<22} {worse} of {len(both)} frames")
        all_filtered = [
            relative(track[i]["filtered_position"], truth[i])
            for i in ids
            if track[i]["filtered_position"]
        ]
        describe("track filtered, all", all_filtered, len(ids))
        lost = sum(1 for i in ids if track[i]["status"] == "lost")
        statuses = {}
        for i in ids:
            statuses[track[i]["status"]] = statuses.get(track[i]["status"], 0) + 1
        print(f"{'statuses':<22} {statuses}; lost {lost}")

    ids = sorted(track, key=lambda i: track[i]["frame"])
    report("all frames", ids)
    if args.rim_out is not None:
        report(f"frames before {args.rim_out}", [i for i in ids if track[i]["frame"] < args.rim_out])
        report(f"frames from {args.rim_out}", [i for i in ids if track[i]["frame"] >= args.rim_out])


if __name__ == "__main__":
    main()
