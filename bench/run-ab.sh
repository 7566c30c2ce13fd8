#!/bin/sh
# Two commits side by side (docs/BENCHMARKS.md, "Changes measured old
# against new"): builds cuboid-bench at each (git worktrees under
# build/ab/), then renders the same views with both, the two processes
# alternating for ROUNDS rounds so that the other guest's noise hits both
# alike, and prints bench/abcmp.py's table (per-view median of the rounds'
# medians, new/old per view). Code that cannot be switched at run time
# (a loop's shape, a set-up path) can only be compared this way; what can
# be switched is compared in one process (--isa, --skip-list, --threads,
# --budget-list).
#   bench/run-ab.sh OLD NEW VOLUME [cuboid-bench options...]
# Environment: ROUNDS=3, FRAMES=3, OUT=build/ab (the builds and the jsonl).
# Example: bench/run-ab.sh a938b21 ab7bd0c volumes/ch2.nii.gz --interp linear
set -eu
[ $# -ge 3 ] || { sed -n '2,14p' "$0" >&2; exit 2; }
OLD=$1 NEW=$2 VOL=$3
shift 3
ROUNDS=${ROUNDS:-3}
FRAMES=${FRAMES:-3}
OUT=${OUT:-build/ab}
cd "$(dirname "$0")/.."
mkdir -p "$OUT"
for rev in "$OLD" "$NEW"; do
	sha=$(git rev-parse --short "$rev")
	dir="$OUT/$sha"
	if [ ! -x "$dir/build/cuboid-bench" ]; then
		[ -d "$dir" ] || git worktree add -f --detach "$dir" "$sha" >/dev/null
		make -C "$dir" -j2 build/cuboid-bench >/dev/null
	fi
done
old=$OUT/$(git rev-parse --short "$OLD")/build/cuboid-bench
new=$OUT/$(git rev-parse --short "$NEW")/build/cuboid-bench
res="$OUT/$(git rev-parse --short "$OLD")-$(git rev-parse --short "$NEW").jsonl"
: >"$res"
for round in $(seq "$ROUNDS"); do
	for bin in "$old" "$new"; do
		tag=$(basename "$(dirname "$(dirname "$bin")")")
		"$bin" --volume "$VOL" --size 512x512 --frames "$FRAMES" --threads 1 \
			--views quick "$@" 2>/dev/null |
			python3 -c 'import json,sys
for l in sys.stdin:
    r = json.loads(l)
    r["rev"] = sys.argv[1]; r["round"] = int(sys.argv[2])
    print(json.dumps(r))' "$tag" "$round" >>"$res"
	done
done
python3 bench/abcmp.py "$res"
