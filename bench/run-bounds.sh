#!/bin/sh
# The machine's own bounds (docs/BENCHMARKS.md, "Machine bounds"), one core:
# memory (build/bounds: sequential bandwidth, independent and dependent
# random-line loads over 1 GiB) and compute (cuboid-bench's brute-force
# loop on a 24^3 volume, 14 KiB, resident in L1, sampled at 1/20 voxel so
# each ray takes ~500 samples and per-ray set-up is amortised), for the
# scalar loop and each vector loop the CPU has, nearest and trilinear.
#   bench/run-bounds.sh [OUTDIR]     (default build/bench-bounds)
set -eu
OUT=${1:-build/bench-bounds}
mkdir -p "$OUT"
cc -std=c11 -O2 -Wall -Wextra -Werror -o build/bounds bench/bounds.c
echo "== build/bounds 1024" >&2
build/bounds 1024 | tee "$OUT/memory.json"
for interp in nearest linear; do
	for loop in scalar avx2 avx512; do
		flags="--volume phantom:shells:24 --size 256x256 --frames 5 --threads 1 --views quick --algos pixel --compositing back-to-front --no-skip --step 0.05 --interp $interp --isa $loop"
		echo "== build/cuboid-bench $flags" >&2
		build/cuboid-bench $flags >"$OUT/compute-$interp-$loop.jsonl"
		python3 - "$OUT/compute-$interp-$loop.jsonl" "$interp" "$loop" <<'PY'
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1]) if '"summary"' not in l]
ns = sorted(r["ns_per_sample"] for r in rows)
print(json.dumps({"compute": sys.argv[2], "loop": sys.argv[3],
                  "best_ns": round(ns[0], 3), "median_ns": round(ns[len(ns)//2], 3),
                  "worst_ns": round(ns[-1], 3)}))
PY
	done
done
