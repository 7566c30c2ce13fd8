#!/usr/bin/env python3
"""Markdown tables from cuboid-bench JSON lines (one file per run)."""
import json
import sys
from collections import defaultdict


def main(paths):
    print("| run | views | best pixel ns | worst pixel ns | best tiled ns | worst tiled ns"
          " | best cuboid ns | worst cuboid ns | worst pixel / best pixel"
          " | worst tiled / best pixel | best cuboid / best pixel"
          " | worst cuboid / best pixel | worst cuboid / worst tiled |")
    print("|" + "---|" * 13)
    details = []
    runs = []
    for path in paths:
        # One run per file, or per sample loop when cuboid-bench ran
        # several side by side (--isa a,b: rows and summaries carry "isa").
        rows, summaries = defaultdict(list), {}
        for line in open(path):
            d = json.loads(line)
            if d.get("summary"):
                summaries[d.get("isa")] = d
            else:
                rows[d.get("isa")].append(d)
        base = path.rsplit("/", 1)[-1].rsplit(".", 1)[0]
        for isa, summary in summaries.items():
            name = f"{base} [{isa}]" if len(summaries) > 1 else base
            runs.append((name, rows[isa], summary))
    for name, rows, summary in runs:
        s = summary
        print(f"| {name} | {s['views']} | {s['best_pixel_ns']:.2f} | {s['worst_pixel_ns']:.2f}"
              f" | {s['best_tiled_ns']:.2f} | {s['worst_tiled_ns']:.2f}"
              f" | {s['best_cuboid_ns']:.2f} | {s['worst_cuboid_ns']:.2f}"
              f" | {s['worst_pixel_over_best_pixel']:.2f} | {s['worst_tiled_over_best_pixel']:.2f}"
              f" | {s['best_cuboid_over_best_pixel']:.2f} | {s['worst_cuboid_over_best_pixel']:.2f}"
              f" | {s['worst_cuboid_over_worst_tiled']:.2f} |")
        details.append((name, rows))
    print("\n| run | median ms pixel | tiled | cuboid | slowest view ms pixel | tiled | cuboid"
          " | cuboid / pixel (median) | cuboid / pixel (slowest) | cuboid / tiled (slowest) |")
    print("|" + "---|" * 10)
    for name, rows in details:
        med, worst = {}, {}
        for algo in ("pixel", "tiled", "cuboid"):
            ms = sorted(r["median_ms"] for r in rows if r["algo"] == algo)
            med[algo] = ms[len(ms) // 2] if ms else float("nan")
            worst[algo] = ms[-1] if ms else float("nan")
        print(f"| {name} | {med['pixel']:.1f} | {med['tiled']:.1f} | {med['cuboid']:.1f}"
              f" | {worst['pixel']:.1f} | {worst['tiled']:.1f} | {worst['cuboid']:.1f}"
              f" | {med['cuboid'] / med['pixel']:.2f} | {worst['cuboid'] / worst['pixel']:.2f}"
              f" | {worst['cuboid'] / worst['tiled']:.2f} |")
    for name, rows in details:
        by_view = defaultdict(dict)
        for r in rows:
            by_view[r["view"]][r["algo"]] = r
        print(f"\n#### {name}: median ms per frame (ns per sample)\n")
        print("| view | az | el | pixel | tiled | cuboid | cuboid / pixel |")
        print("|---|---|---|---|---|---|---|")
        for v, a in by_view.items():
            p, t, c = a.get("pixel"), a.get("tiled"), a.get("cuboid")
            if not (p and t and c):
                continue
            print(f"| {v} | {p['az']:.0f} | {p['el']:.0f}"
                  f" | {p['median_ms']:.1f} ({p['ns_per_sample']:.2f})"
                  f" | {t['median_ms']:.1f} ({t['ns_per_sample']:.2f})"
                  f" | {c['median_ms']:.1f} ({c['ns_per_sample']:.2f})"
                  f" | {c['median_ms'] / p['median_ms']:.2f} |")


if __name__ == "__main__":
    main(sys.argv[1:])
