#!/usr/bin/env python3
"""Old against new from bench/run-ab.sh's jsonl (rows tagged with rev and
round), docs/BENCHMARKS.md:
    bench/abcmp.py FILE.jsonl
Per algorithm: each revision's median over the views of the per-view
median (over rounds) of the frame's median ms, and new/old per view:
median, smallest and largest."""
import collections
import json
import statistics
import sys

rows = [json.loads(l) for l in open(sys.argv[1])]
meta = next(r for r in rows if r.get("summary"))
rows = [r for r in rows if not r.get("summary")]
revs = list(dict.fromkeys(r["rev"] for r in rows))
if len(revs) != 2:
    sys.exit("abcmp: expected rows of two revisions, got %r" % revs)
old, new = revs
ms = collections.defaultdict(list)
for r in rows:
    ms[(r["algo"], r["isa"], r["view"], r["rev"])].append(r["median_ms"])
print(f"\n{meta['volume']} {meta['interp']} ({meta['views']} views, "
      f"{meta['frames']} frames, {meta['threads']} thread(s))\n")
print(f"| algo | loop | {old} median ms | {new} median ms | new/old median | smallest | largest |")
print("|---|---|---|---|---|---|---|")
for algo, isa in sorted(set((r["algo"], r["isa"]) for r in rows)):
    views = sorted(set(r["view"] for r in rows
                       if r["algo"] == algo and r["isa"] == isa))
    per = {rev: {v: statistics.median(ms[(algo, isa, v, rev)]) for v in views}
           for rev in (old, new)}
    ratio = [per[new][v] / per[old][v] for v in views]
    print(f"| {algo} | {isa} | {statistics.median(per[old].values()):.1f} | "
          f"{statistics.median(per[new].values()):.1f} | "
          f"{statistics.median(ratio):.3f} | {min(ratio):.3f} | {max(ratio):.3f} |")
