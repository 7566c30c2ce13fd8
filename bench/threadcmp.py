#!/usr/bin/env python3
"""Thread scaling from cuboid-bench --threads 1,N output, measured side by
side (docs/BENCHMARKS.md, section 6):
    bench/threadcmp.py FILE.jsonl [...]
Per file and algorithm: the median over the views of the per-view median
ms at each thread count, the slowest view, and the speed-up over 1 thread
(at the median, at the slowest view, and the smallest per-view one)."""
import json
import statistics
import sys

for path in sys.argv[1:]:
    rows = [json.loads(l) for l in open(path)]
    meta = next(r for r in rows if r.get("summary"))
    rows = [r for r in rows if not r.get("summary")]
    counts = sorted(set(r["threads"] for r in rows))
    print(f"\n{meta['volume']} {meta['interp']} ({meta['views']} views, "
          f"{meta['frames']} frames, {meta['isa']}, skip {meta['skip']})\n")
    print("| algo | " + " | ".join(f"{t} thread(s) median / slowest ms" for t in counts)
          + " | " + " | ".join(f"speed-up {t}t: median / slowest / smallest" for t in counts[1:]) + " |")
    print("|---" * (1 + 2 * len(counts) - 1) + "|")
    for algo in ("pixel", "tiled", "cuboid"):
        by = {t: {r["view"]: r["median_ms"] for r in rows
                  if r["algo"] == algo and r["threads"] == t} for t in counts}
        if not by[counts[0]]:
            continue
        med = {t: statistics.median(by[t].values()) for t in counts}
        worst = {t: max(by[t].values()) for t in counts}
        cells = [f"{med[t]:.1f} / {worst[t]:.1f}" for t in counts]
        ups = []
        for t in counts[1:]:
            per_view = min(by[counts[0]][v] / by[t][v] for v in by[t])
            ups.append(f"{med[counts[0]] / med[t]:.2f} / "
                       f"{worst[counts[0]] / worst[t]:.2f} / {per_view:.2f}")
        print(f"| {algo} | " + " | ".join(cells) + " | " + " | ".join(ups) + " |")
