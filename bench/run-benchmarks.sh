#!/bin/sh
# Produces the tables of docs/BENCHMARKS.md: cuboid-bench over the view
# sweep for each volume, brute force (back to front, no termination), with
# the vector loop and with the paper's scalar loop, then a markdown summary.
#   bench/run-benchmarks.sh [OUTDIR]      (default build/bench)
# Environment: SIZES="256 512 1024", FRAMES=5, THREADS=1, VIEWS=all,
# CH2=volumes/ch2.nii.gz (skipped if missing), MODES="vector scalar".
set -eu
OUT=${1:-build/bench}
SIZES=${SIZES:-"256 512 1024"}
FRAMES=${FRAMES:-5}
THREADS=${THREADS:-1}
VIEWS=${VIEWS:-all}
CH2=${CH2:-volumes/ch2.nii.gz}
MODES=${MODES:-"vector scalar"}
mkdir -p "$OUT"
run() { # name volume mode
	flags="--compositing back-to-front --frames $FRAMES --threads $THREADS --views $VIEWS --size 512x512"
	[ "$3" = scalar ] && flags="$flags --scalar"
	echo "== $1 $3: build/cuboid-bench --volume $2 $flags" >&2
	build/cuboid-bench --volume "$2" $flags >"$OUT/$1-$3.jsonl"
}
for n in $SIZES; do
	for m in $MODES; do run "shells$n" "phantom:shells:$n" "$m"; done
done
if [ -f "$CH2" ]; then
	for m in $MODES; do run ch2 "$CH2" "$m"; done
fi
python3 bench/summarize.py "$OUT"/*.jsonl
