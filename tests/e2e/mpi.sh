#!/bin/sh
# One volume across MPI ranks (docs/SCALING.md, "One volume across MPI
# ranks"): build/cuboid-render-mpi under `mpirun -n 2`, 3 and 4
# (oversubscribed: this machine has 2 cores) gives cuboid-render's PNG
# byte for byte (cmp), for
#   - the 32 bench views (cuboid-bench --views all: 26 axis, edge and
#     corner directions, 6 oblique), perspective, every traversal, nearest
#     and trilinear;
#   - the same views orthographic (one sweep; el 0 puts every ray parallel
#     to the slab planes), cuboid order, nearest and trilinear;
#   - eyes inside the volume (perspective, both sweeps), every traversal,
#     and there every blend mode, shading, back-to-front compositing and
#     the scalar loop;
#   - a phantom spec (loaded whole, then cut) beside the raw file (read
#     slab by slab);
#   - the ray states pipelined in bands of 32 rows (the default: 2 bands),
#     of 7 (10 uneven bands, the eyes inside) and as one frame (--band 0),
#     only the states that carry samples (the default) and all (--dense);
# and that every rank holds only its slab and halo: resident bytes at most
# the whole volume's times (slices held + 1) / (slices + 2), and no more
# slices held than ceil(slices / K) + 2 halo.
# Skips (exit 0) where mpirun or the MPI binary is missing.
set -eu
BUILD=${BUILD:-build}
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
case "$BUILD" in /*) ;; *) BUILD="$ROOT/$BUILD" ;; esac
# shellcheck source=scripts/mpi-env.sh
mpi_test=mpi.sh mpi_bin=cuboid-render-mpi
. "$ROOT/scripts/mpi-env.sh"
TMP=$(mktemp -d /tmp/cuboid-mpi.XXXXXX)
trap 'rm -rf "$TMP"' EXIT INT TERM
fail=0 checked=0
N=48 W=80 H=64 NZ=48
RAW="$TMP/shells_${N}x${N}x${N}_uint8.raw"
"$BUILD/cuboid-phantom" shells $N "$RAW" >/dev/null

# cuboid-bench's 32 views, as NAME AZ EL
awk 'BEGIN { pi = atan2(0, -1); s = "-0+"
	for (z = -1; z <= 1; z++) for (y = -1; y <= 1; y++) for (x = -1; x <= 1; x++) {
		n = (x != 0) + (y != 0) + (z != 0)
		if (n == 0) continue
		t = z / sqrt(n)
		el = atan2(t, sqrt(1 - t * t)) * 180 / pi
		az = (x == 0 && y == 0) ? 0 : atan2(x, -y) * 180 / pi
		printf "%s%s%s %.12g %.12g\n", substr(s, x + 2, 1), substr(s, y + 2, 1), substr(s, z + 2, 1), az, el
	}
	print "obl1 30 20"; print "obl2 75 -15"; print "obl3 160 40"
	print "obl4 250 -55"; print "obl5 305 10"; print "obl6 12 67" }' >"$TMP/views32"
# views from inside: up, down, along the planes, oblique
printf 'in-up 20 80\nin-down 200 -75\nin-flat 90 0\nin-obl1 30 20\nin-obl2 250 -40\nin-obl3 135 5\n' >"$TMP/views-in"

# [BAND=ROWS] [DENSE=1] run TAG VOLUME VIEWS K PARAMS...: the K-rank images
# of VIEWS (bands of ROWS, default 32; every state sent with DENSE, else
# only those that carry samples) against cuboid-render's with the same
# PARAMS, and the ranks' bytes
run() {
	tag=$1 vol=$2 views=$3 k=$4
	shift 4
	mkdir -p "$TMP/$tag"
	if ! mpirun --oversubscribe -n "$k" "$BUILD/cuboid-render-mpi" --volume "$vol" \
		--views "$views" --w $W --h $H --band "${BAND:-32}" ${DENSE:+--dense} "$@" -o "$TMP/$tag/mpi-%s.png" \
		>"$TMP/$tag/out" 2>"$TMP/$tag/err"; then
		echo "FAIL $tag: mpirun -n $k exited non-zero:" >&2
		tail -5 "$TMP/$tag/err" >&2
		fail=$((fail + 1))
		return
	fi
	while read -r name az el; do
		ref="$TMP/$tag/one-$name.png"
		"$BUILD/cuboid-render" --volume "$vol" --az "$az" --el "$el" --w $W --h $H \
			"$@" -o "$ref" >/dev/null
		checked=$((checked + 1))
		if ! cmp -s "$ref" "$TMP/$tag/mpi-$name.png"; then
			echo "FAIL $tag: view $name ($az, $el) differs from cuboid-render $*" >&2
			fail=$((fail + 1))
		fi
	done <"$views"
	# each rank: resident <= whole (held + 1) / (N + 2), held <= ceil(N/K) + 2 halo
	if ! awk -v n="$NZ" -v k="$k" -v tag="$tag" '
		/ rank=/ {
			for (i = 1; i <= NF; i++) { split($i, kv, "="); f[kv[1]] = kv[2] }
			split(f["held"], h, /\.\./)
			held = h[2] - h[1]
			most = int((n + k - 1) / k) + 2 * f["halo"]
			if (held > most || f["resident_bytes"] * (n + 2) > f["whole_bytes"] * (held + 1)) {
				printf "FAIL %s: rank %s holds %d slices, %s of %s bytes (at most %d slices)\n",
					tag, f["rank"], held, f["resident_bytes"], f["whole_bytes"], most > "/dev/stderr"
				bad = 1
			}
			ranks++
		}
		END { exit bad || ranks == 0 }' "$TMP/$tag/out"; then
		fail=$((fail + 1))
	fi
	rm -f "$TMP/$tag"/*.png
}

for k in 2 3 4; do
	for algo in pixel tiled cuboid; do
		for interp in nearest linear; do
			run "persp-$k-$algo-$interp" "$RAW" "$TMP/views32" $k --algo $algo --interp $interp
		done
		BAND=7 run "inside-$k-$algo" "$RAW" "$TMP/views-in" $k --algo $algo --interp linear --dist 0.3
	done
	for interp in nearest linear; do
		run "ortho-$k-$interp" "$RAW" "$TMP/views32" $k --ortho 1 --interp $interp
	done
done
k=3
for mode in "--blend mip" "--blend minip --tf xray" "--blend average --tf xray" \
	"--blend iso --iso 100" "--blend iso --iso 60 --step 2.5" "--shade 1" \
	"--compositing back-to-front" "--isa scalar --shade 1" "--termination 0.5"; do
	# shellcheck disable=SC2086 # the mode is several words
	run "modes-$(echo "$mode" | tr -c 'a-z0-9\n' _)" "$RAW" "$TMP/views-in" $k \
		--interp linear --dist 0.3 $mode
done
for k in 2 3 4; do
	DENSE=1 run "dense-$k" "$RAW" "$TMP/views-in" $k --interp linear --dist 0.3
	DENSE=1 run "dense-ortho-$k" "$RAW" "$TMP/views32" $k --ortho 1
done
NZ=40
BAND=0 run "phantom-4" "phantom:ml:40" "$TMP/views-in" 4 --interp linear --shade 1

if [ "$fail" -ne 0 ]; then
	echo "mpi.sh: $fail of $checked images or rank checks failed" >&2
	exit 1
fi
echo "mpi.sh: $checked images from 2, 3 and 4 ranks, byte-identical to cuboid-render; every rank held its slab and halo only"
