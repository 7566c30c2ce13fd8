#!/bin/sh
# Produces the tables of docs/BENCHMARKS.md: cuboid-bench over the view
# sweep for each volume, then a markdown summary. Modes:
#   paper   the published algorithms: back to front, no termination, no
#           skipping, scalar loop, cuboid order with fixed 128x8x8 cuboids
#   brute   the same brute-force work with this project's loops: 8-ray
#           vector loop, view-dependent cuboid shape (back to front, no
#           termination, no skipping)
#   product the defaults: front to back, termination at 0.99, the widest
#           vector loop, empty-space skipping where it pays (skip=auto)
#   skip    the defaults with empty-space skipping forced on (--skip)
#   noskip  the defaults with empty-space skipping off (--no-skip)
#   bench/run-benchmarks.sh [OUTDIR]      (default build/bench)
# Environment: SIZES="256 512 1024", FRAMES=5, THREADS=1, VIEWS=all,
# CH2=volumes/ch2.nii.gz (skipped if missing), MODES="paper brute".
set -eu
OUT=${1:-build/bench}
SIZES=${SIZES:-"256 512 1024"}
FRAMES=${FRAMES:-5}
THREADS=${THREADS:-1}
VIEWS=${VIEWS:-all}
CH2=${CH2:-volumes/ch2.nii.gz}
MODES=${MODES:-"paper brute"}
mkdir -p "$OUT"
run() { # name volume mode
	flags="--frames $FRAMES --threads $THREADS --views $VIEWS --size 512x512"
	case "$3" in
	paper) flags="$flags --paper" ;;
	brute) flags="$flags --compositing back-to-front --no-skip" ;;
	product) ;;
	skip) flags="$flags --skip" ;;
	noskip) flags="$flags --no-skip" ;;
	*) echo "unknown mode $3" >&2; exit 2 ;;
	esac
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
