#!/bin/sh
# Shading's cost and cuboid order against tiled order with it (issue 13's
# targets; docs/BENCHMARKS.md, section 12): cuboid-bench over all 32
# views, tiled and cuboid order interleaved per view, 1 and 2 threads,
# 512x512, trilinear, unshaded then shaded, on the MRI ch2 (tf mri) and
# the 512^3 Marschner-Lobb phantom (the defaults' grey TF); then
# bench/shadecmp.py's table (shaded / unshaded per view) and
# bench/cuboid-vs-tiled.py's of the shaded runs. The unshaded and shaded
# runs alternate ROUNDS times, and shadecmp.py takes each view's fastest
# round of each, so that a burst of the other guest's load in one run
# does not make a view's ratio.
#   bench/run-shading.sh [OUTDIR]     (default build/bench-shading)
# Environment: FRAMES=3, VIEWS=all, ROUNDS=2, CH2=volumes/ch2.nii.gz
# (skipped if missing), ML=phantom:ml:512 (empty: skipped); BASE and LIT,
# the flags of the two runs compared (default "--shade 0" and "--shade
# 1"): BASE="--shade 1" LIT="--shade 1 --grad_opacity 3,20" measures
# gradient opacity's cost over shading the same way.
set -eu
OUT=${1:-build/bench-shading}
FRAMES=${FRAMES:-3}
VIEWS=${VIEWS:-all}
ROUNDS=${ROUNDS:-2}
CH2=${CH2:-volumes/ch2.nii.gz}
ML=${ML-phantom:ml:512}
BASE=${BASE:---shade 0}
LIT=${LIT:---shade 1}
mkdir -p "$OUT"
[ -x build/cuboid-bench ] || make -j2 tools
run() { # name volume tf
	rm -f "$OUT/$1"-shade*.jsonl
	for round in $(seq "$ROUNDS"); do
		for shade in 0 1; do
			[ "$shade" = 0 ] && these=$BASE || these=$LIT
			flags="--views $VIEWS --frames $FRAMES --threads 1,2 --algos tiled,cuboid --size 512x512 --interp linear --tf $3 $these"
			echo "== $1 shade=$shade round $round: build/cuboid-bench --volume $2 $flags" >&2
			build/cuboid-bench --volume "$2" $flags >>"$OUT/$1-shade$shade.jsonl"
		done
	done
}
[ -f "$CH2" ] && run ch2 "$CH2" mri
[ -n "$ML" ] && run ml512 "$ML" grey
python3 bench/shadecmp.py "$OUT"
python3 bench/cuboid-vs-tiled.py "$OUT"/*-shade1.jsonl
