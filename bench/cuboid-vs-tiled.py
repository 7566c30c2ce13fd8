#!/usr/bin/env python3
"""Cuboid order against tiled order, view by view (issue 12's targets).

Reads cuboid-bench JSON lines (one file per cuboid-bench run, or stdin)
from runs with --algos tiled,cuboid, and prints for every variant (volume,
interpolation, loop, threads, budget) the ratio cuboid / tiled of the
median frame times at each view, then one summary row: the median and the
worst ratio, the view it occurs at, and the lane use and samples per
resume of cuboid order. A file that holds several rounds of the same run
(bench/run-targets.sh's ROUNDS) counts each view's fastest round of each
algorithm, as bench/shadecmp.py does, so that a burst of another guest's
load in one round does not make a view's ratio.
"""
import json
import statistics
import sys
from collections import defaultdict


def variants(lines):
    rows = defaultdict(dict)   # variant -> view -> algo -> row
    order = []
    volume = interp = None
    for line in lines:
        d = json.loads(line)
        if d.get("summary"):
            volume, interp = d.get("volume"), d.get("interp")
            continue
        # the loop is a column, not part of the key: at 2 GiB and more
        # only cuboid order runs the vector loops (its isa is shown)
        key = (d.get("threads"), d.get("budget"), d.get("skip"))
        algos = rows[key].setdefault(d["view"], {})
        old = algos.get(d["algo"])
        if old is None or d["median_ms"] < old["median_ms"]:
            algos[d["algo"]] = d
        if key not in order:
            order.append(key)
    return volume, interp, [(k, rows[k]) for k in order]


def main(paths):
    print("| volume | interp | isa | threads | budget | median cuboid/tiled"
          " | worst (view) | best (view) | views <= 1.05 | lane use"
          " | samples per resume |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for path in paths or ["-"]:
        f = sys.stdin if path == "-" else open(path)
        table(f)


def table(f):
    """One run's rows (one cuboid-bench invocation)."""
    volume, interp, vs = variants(l for l in f if l.startswith("{"))
    for (threads, budget, skip), views in vs:
        isas = {a: r.get("isa") for v in views.values() for a, r in v.items()}
        isa = isas.get("cuboid", "?")
        if isas.get("tiled") != isa:
            isa += f" (tiled: {isas.get('tiled')})"
        ratios = []
        lanes, per = [], []
        for view, algos in views.items():
            if "tiled" in algos and "cuboid" in algos:
                r = algos["cuboid"]["median_ms"] / algos["tiled"]["median_ms"]
                ratios.append((r, view))
                c = algos["cuboid"]
                if "lane_use" in c:
                    lanes.append(c["lane_use"])
                if "samples_per_resume" in c:
                    per.append(c["samples_per_resume"])
        if not ratios:
            continue
        med = statistics.median(r for r, _ in ratios)
        worst, best = max(ratios), min(ratios)
        ok = sum(r <= 1.05 for r, _ in ratios)
        print(f"| {volume} | {interp} | {isa} | {threads} | {budget} | {med:.3f}"
              f" | {worst[0]:.3f} ({worst[1]}) | {best[0]:.3f} ({best[1]})"
              f" | {ok}/{len(ratios)}"
              f" | {statistics.median(lanes) if lanes else 0:.2f}"
              f" | {statistics.median(per) if per else 0:.0f} |")


if __name__ == "__main__":
    main(sys.argv[1:])
