#!/bin/sh
# Issue 12's targets table (docs/BENCHMARKS.md, section 10): cuboid order
# against tiled order with the product defaults, the 32 views, 1 and 2
# threads side by side, nearest and trilinear, on the two 512^3 phantoms
# and the real MRIs (ch2, and ch2better when CH2BETTER names it), each
# run ROUNDS times into one file per volume and interpolation; then
# bench/cuboid-vs-tiled.py's table, which takes each view's fastest round
# of each order.
#   bench/run-targets.sh [OUTDIR]     (default build/bench-targets)
# Environment: FRAMES=5, ROUNDS=2, VIEWS=all, CH2=volumes/ch2.nii.gz,
# CH2BETTER (mricron-data's ch2better.nii.gz; empty: skipped),
# PHANTOMS="ml shells" (empty: skipped).
set -eu
OUT=${1:-build/bench-targets}
FRAMES=${FRAMES:-5}
ROUNDS=${ROUNDS:-2}
VIEWS=${VIEWS:-all}
CH2=${CH2:-volumes/ch2.nii.gz}
CH2BETTER=${CH2BETTER:-}
PHANTOMS=${PHANTOMS-ml shells}
mkdir -p "$OUT"
[ -x build/cuboid-bench ] || make -j2 tools
run() { # name volume tf
	for interp in nearest linear; do
		rm -f "$OUT/$1-$interp.jsonl"
		for round in $(seq "$ROUNDS"); do
			flags="--tf $3 --size 512x512 --frames $FRAMES --threads 1,2 --views $VIEWS --interp $interp --algos tiled,cuboid"
			echo "== $1 round $round: build/cuboid-bench --volume $2 $flags" >&2
			build/cuboid-bench --volume "$2" $flags >>"$OUT/$1-$interp.jsonl"
		done
	done
}
for p in $PHANTOMS; do
	run "$p-512" "phantom:$p:512" grey
done
[ -f "$CH2" ] && run ch2 "$CH2" mri
[ -n "$CH2BETTER" ] && [ -f "$CH2BETTER" ] && run ch2better "$CH2BETTER" mri
python3 bench/cuboid-vs-tiled.py "$OUT"/*.jsonl
