#!/usr/bin/env python3
"""Shaded against unshaded frame times (bench/run-shading.sh's output).

For every NAME-shade0.jsonl / NAME-shade1.jsonl pair in DIR, and every
(algorithm, threads), prints the median and the largest over the views of
shaded / unshaded median frame time, with the view of the largest. A file
may hold several rounds (run-shading.sh's ROUNDS): each view's fastest
round counts.
"""
import glob
import json
import os
import statistics
import sys


def load(path):
    rows = {}
    for line in open(path):
        d = json.loads(line)
        if d.get("summary") or "view" not in d:
            continue
        key = (d["algo"], d["threads"], d["view"])
        rows[key] = min(rows.get(key, d["median_ms"]), d["median_ms"])
    return rows


def main(out):
    print("| volume | algo | threads | shaded/unshaded median | worst (view)"
          " | shaded ms median |")
    print("|---|---|---|---|---|---|")
    for plain in sorted(glob.glob(os.path.join(out, "*-shade0.jsonl"))):
        name = os.path.basename(plain)[:-len("-shade0.jsonl")]
        a, b = load(plain), load(plain.replace("-shade0", "-shade1"))
        keys = sorted({(k[0], k[1]) for k in a})
        for algo, threads in keys:
            views = [k[2] for k in a if k[:2] == (algo, threads) and k in b]
            ratios = {v: b[(algo, threads, v)] / a[(algo, threads, v)]
                      for v in views}
            worst = max(ratios, key=ratios.get)
            shaded = statistics.median(b[(algo, threads, v)] for v in views)
            print(f"| {name} | {algo} | {threads} | "
                  f"{statistics.median(ratios.values()):.2f} | "
                  f"{ratios[worst]:.2f} ({worst}) | {shaded:.1f} |")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "build/bench-shading")
