#!/bin/sh
# Empty-space skipping side by side (docs/BENCHMARKS.md, section 4):
# cuboid-bench with --skip-list on,off (interleaved per view) over the
# quick views, one thread, 512x512, nearest and trilinear, on the MRI ch2
# and the shells phantom at each size; then bench/skipcmp.py's tables.
#   bench/run-skip.sh [OUTDIR]     (default build/bench-skip)
# Environment: SIZES="256 512 1024", FRAMES=3, THREADS=1,
# CH2=volumes/ch2.nii.gz (skipped if missing).
set -eu
OUT=${1:-build/bench-skip}
SIZES=${SIZES:-"256 512 1024"}
FRAMES=${FRAMES:-3}
THREADS=${THREADS:-1}
CH2=${CH2:-volumes/ch2.nii.gz}
mkdir -p "$OUT"
[ -x build/cuboid-bench ] || make -j2 tools
run() { # name volume
	for interp in nearest linear; do
		flags="--views quick --frames $FRAMES --threads $THREADS --size 512x512 --interp $interp --skip-list on,off"
		echo "== $1 $interp: build/cuboid-bench --volume $2 $flags" >&2
		build/cuboid-bench --volume "$2" $flags >"$OUT/$1-$interp.jsonl"
	done
}
[ -f "$CH2" ] && run ch2 "$CH2"
for n in $SIZES; do run "shells$n" "phantom:shells:$n"; done
python3 bench/skipcmp.py "$OUT"/*.jsonl
