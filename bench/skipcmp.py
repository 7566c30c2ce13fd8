#!/usr/bin/env python3
"""Side-by-side table of empty-space skipping settings from cuboid-bench
--skip-list output (docs/BENCHMARKS.md, section 4):
    bench/skipcmp.py FILE.jsonl [...]
Per file (one volume and interpolation) and algorithm: the median over the
views of the per-view median ms, and the slowest view, for each skip
setting, the ratio to skip=off, and the share of samples skipped."""
import json
import statistics
import sys

for path in sys.argv[1:]:
    rows = [json.loads(l) for l in open(path)]
    meta = next(r for r in rows if r.get("summary"))
    rows = [r for r in rows if not r.get("summary")]
    skips = list(dict.fromkeys(r["skip"] for r in rows))
    print(f"\n{meta['volume']} {meta['interp']} ({meta['views']} views, "
          f"{meta['frames']} frames, {meta['threads']} thread(s), {meta['isa']})\n")
    print("| algo | " + " | ".join(f"skip={s} median / slowest ms" for s in skips)
          + " | " + " | ".join(f"{s}/off" for s in skips if s != "off")
          + " | skipped |")
    print("|---" * (2 + len(skips) + len([s for s in skips if s != "off"])) + "|")
    for algo in ("pixel", "tiled", "cuboid"):
        by = {s: [r for r in rows if r["algo"] == algo and r["skip"] == s] for s in skips}
        if not by[skips[0]]:
            continue
        med = {s: statistics.median(r["median_ms"] for r in by[s]) for s in skips}
        worst = {s: max(r["median_ms"] for r in by[s]) for s in skips}
        cells = [f"{med[s]:.1f} / {worst[s]:.1f}" for s in skips]
        ratios = []
        if "off" in skips:
            ratios = [f"{med[s] / med['off']:.2f} / {worst[s] / worst['off']:.2f}"
                      for s in skips if s != "off"]
        on = by.get("on") or by[skips[0]]
        share = statistics.median(r["skipped"] / r["samples"] for r in on)
        auto = by.get("auto")
        note = ""
        if auto:
            note = f" (auto on in {sum(r['skipping'] for r in auto)}/{len(auto)} views)"
        print(f"| {algo} | " + " | ".join(cells) + " | " + " | ".join(ratios)
              + f" | {share * 100:.0f} %{note} |")
