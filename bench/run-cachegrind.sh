#!/bin/sh
# Cache misses per traversal and view, counted by cachegrind's simulator
# (repeatable whatever else the machine does): D1 32 KiB 8-way, LL 8 MiB
# 16-way (the part of the shared L3 a guest can count on), 64-byte lines.
# One frame of cuboid-render per run; a 2x2 frame of the same volume is
# the baseline (loading and generating the volume), subtracted.
#   bench/run-cachegrind.sh [OUTDIR]   (default build/bench-cachegrind)
# Environment: N (volume side, 256), SIZE (256x256), MODES ("paper brute"),
# VIEWS ("0:0 90:90 45:35" as az:el), ALGOS ("pixel tiled cuboid").
set -eu
OUT=${1:-build/bench-cachegrind}
N=${N:-256}
SIZE=${SIZE:-256x256}
MODES=${MODES:-"paper brute"}
VIEWS=${VIEWS:-"0:0 90:90 45:35"}
ALGOS=${ALGOS:-"pixel tiled cuboid"}
mkdir -p "$OUT"
CG="valgrind --tool=cachegrind --cache-sim=yes --D1=32768,8,64 --LL=8388608,16,64"
misses() { # file -> "D1 LL" data read+write misses (cg_annotate 3.19 columns)
	cg_annotate "$1" 2>/dev/null | awk '/PROGRAM TOTALS/ {
		gsub(",", ""); print $9 + $15, $11 + $17; exit }'
}
run() { # tag size az el algo mode-flags
	f="$OUT/cg.$1"
	$CG --cachegrind-out-file="$f" build/cuboid-render --volume "phantom:shells:$N" \
		--size "$2" --az "$3" --el "$4" --algo "$5" --threads 1 $6 -o /dev/null \
		>/dev/null 2>&1
	misses "$f"
}
echo "| mode | view (az, el) | algo | D1 misses (M) | LL misses (M) |"
echo "|---|---|---|---|---|"
for mode in $MODES; do
	case $mode in
	paper) mf="--paper" ;;
	brute) mf="--compositing back-to-front --no-skip" ;;
	product) mf="" ;;
	*) echo "unknown mode $mode" >&2; exit 2 ;;
	esac
	set -- $(run "base-$mode" 2x2 0 0 pixel "$mf")
	b1=$1 b2=$2
	for v in $VIEWS; do
		az=${v%:*} el=${v#*:}
		for a in $ALGOS; do
			set -- $(run "$mode-$az-$el-$a" "$SIZE" "$az" "$el" "$a" "$mf")
			awk -v m="$mode" -v az="$az" -v el="$el" -v a="$a" -v d="$1" -v l="$2" \
				-v b1="$b1" -v b2="$b2" 'BEGIN { printf "| %s | %s, %s | %s | %.2f | %.2f |\n",
				m, az, el, a, (d - b1) / 1e6, (l - b2) / 1e6 }'
		done
	done
done
