#!/bin/sh
# The peers benchmark, one command (docs/BENCHMARKS.md, "Peers"):
#   bench/peers/run.sh            run as root on Debian 12, from anywhere
# Installs what it needs if missing (python3-vtk9, xvfb, libvolpack1-dev),
# builds the VolPack driver and the volume dumper into build/peers/, writes
# the volumes as raw uint8 (a phantom and the MRI ch2, the same bytes for
# every renderer), renders them with VTK, VolPack and cuboid-render over the
# shared view set (bench/peers/views.txt), and writes build/peers/results.md
# (printed) and results.json.
# Environment: N=512 (phantom side), FRAMES=5, THREADS=1,2, SIZE=512x512,
# VOLUMES="shells ch2", VOLPACK_RAW=1 (0: skip vpRenderRawVolume),
# IMAGE_VIEW=obl1 (the view whose images are kept), VIEWS=bench/peers/views.txt,
# BLEND=composite (mip: VTK's maximum intensity blend against cuboid's
# blend=mip; shaded: VTK's ShadeOn against cuboid's shade=1, both with
# VTK's default lighting; VolPack sits both out),
# OUT=build/peers (volumes, images and results; the binaries stay in
# build/peers).
set -eu
cd "$(dirname "$0")/../.."
BIN=build/peers
OUT=${OUT:-build/peers}
N=${N:-512}
FRAMES=${FRAMES:-5}
THREADS=${THREADS:-1,2}
SIZE=${SIZE:-512x512}
VOLUMES=${VOLUMES:-"shells ch2"}
VOLPACK_RAW=${VOLPACK_RAW:-1}
IMAGE_VIEW=${IMAGE_VIEW:-obl1}
VIEWS=${VIEWS:-bench/peers/views.txt}
BLEND=${BLEND:-composite}

# Packages (Debian's; the system python3, which python3-vtk9 serves).
PKGS="python3-vtk9 xvfb xauth libvolpack1-dev libpng-dev build-essential"
missing=""
for p in $PKGS; do
	dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" ||
		missing="$missing $p"
done
if [ -n "$missing" ]; then
	if [ "$(id -u)" != 0 ]; then
		echo "peers: missing Debian packages:$missing (run as root)" >&2
		exit 1
	fi
	echo "peers: installing$missing" >&2
	export DEBIAN_FRONTEND=noninteractive
	apt-get -y -qq install --no-install-recommends $missing >/dev/null ||
		{ apt-get update -qq && apt-get -y -qq install --no-install-recommends $missing >/dev/null; }
fi

# Our binaries: built only if missing (make all is the project's build).
[ -x build/cuboid-render ] && [ -f build/libcuboid.a ] || make -j2 all

mkdir -p "$BIN" "$OUT"
CFLAGS="-std=c11 -O2 -Wall -Wextra -Werror -D_GNU_SOURCE"
cc $CFLAGS -o "$BIN/volpack_bench" bench/peers/volpack_bench.c \
	-lvolpack -lpng -lz -lm
cc $CFLAGS -Iinclude -o "$BIN/dumpvol" bench/peers/dumpvol.c build/libcuboid.a \
	$(make -s --no-print-directory lib-libs)

args=""
for v in $VOLUMES; do
	case "$v" in
	shells)
		raw="$OUT/shells${N}_${N}x${N}x${N}_uint8.raw"
		[ -s "$raw" ] || "$BIN/dumpvol" "phantom:shells:$N" "$OUT" "shells$N" >/dev/null
		;;
	ch2)
		scripts/fetch-mricron.sh volumes/
		if [ ! -s volumes/ch2.nii.gz ]; then
			echo "peers: no volumes/ch2.nii.gz (mricron-data); skipping ch2" >&2
			continue
		fi
		# cuboid's loader maps ch2 to 8 bits (0.5-99.5 percentile window);
		# the dump is those bytes, for every renderer.
		raw=$("$BIN/dumpvol" volumes/ch2.nii.gz "$OUT" ch2 | cut -d' ' -f1)
		;;
	*) echo "peers: unknown volume $v" >&2; exit 2 ;;
	esac
	args="$args --volume $raw"
done
[ -n "$args" ] || { echo "peers: no volumes" >&2; exit 1; }
extra=""
[ "$VOLPACK_RAW" = 1 ] || extra="--no-volpack-raw"
echo "peers: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'), load $(cut -d' ' -f1-3 /proc/loadavg)" >&2
/usr/bin/python3 bench/peers/peers.py --out "$OUT" --frames "$FRAMES" \
	--threads "$THREADS" --size "$SIZE" --views "$VIEWS" --image-view "$IMAGE_VIEW" \
	--blend "$BLEND" $extra $args
