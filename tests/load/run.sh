#!/bin/sh
# Load test of cuboidd with wrk: bounded in time, every request a new
# viewpoint (viewpoints.lua), N connections.
#
#   tests/load/run.sh [DURATION_S] [CONNECTIONS]      (defaults 10 s, 2)
#
# Starts its own cuboidd (on an ephemeral port, --quiet) on $VOLUMES, by
# default a temp dir holding the 256^3 shells phantom (volumes/ has it after
# `make run`; else it is made with build/cuboid-phantom). Set URL to load an
# already running server instead. Server flags: THREADS (online cores),
# SERVER_ARGS. Request shape: W, H, ALGO, INTERP, FORMAT, VOLUME, EXTRA (see
# viewpoints.lua). Prints frames/s, p50/p90/p99, non-2xx and socket errors;
# exits 1 if any request failed or the server did not stop cleanly.
set -eu
DURATION=${1:-10}
CONNS=${2:-2}
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
BUILD=${BUILD:-build}
case "$BUILD" in /*) ;; *) BUILD="$ROOT/$BUILD" ;; esac
command -v wrk >/dev/null || { echo "run.sh: wrk is not installed (apt-get install wrk)" >&2; exit 1; }

TMP=$(mktemp -d /tmp/cuboid-load.XXXXXX)
PID=""
cleanup() {
	if [ -n "$PID" ] && kill -0 "$PID" 2>/dev/null; then
		kill -TERM "$PID" 2>/dev/null || true
		wait "$PID" 2>/dev/null || true
	fi
	rm -rf "$TMP"
}
trap cleanup EXIT INT TERM

if [ -z "${URL:-}" ]; then
	if [ -z "${VOLUMES:-}" ]; then
		VOLUMES="$TMP/vols"
		mkdir -p "$VOLUMES"
		src="$ROOT/volumes/shells_256x256x256_uint8.raw"
		if [ -s "$src" ]; then
			ln -s "$src" "$VOLUMES/"
		else
			[ -x "$BUILD/cuboid-phantom" ] ||
				make -C "$ROOT" --no-print-directory "$BUILD/cuboid-phantom" >/dev/null
			"$BUILD/cuboid-phantom" shells 256 "$VOLUMES/shells_256x256x256_uint8.raw"
		fi
	fi
	THREADS=${THREADS:-$(nproc)}
	# shellcheck disable=SC2086
	: >"$TMP/out" # before the server starts: the wait below reads it at once
	"$BUILD/cuboidd" --port 0 --volumes "$VOLUMES" --web "$ROOT/web" \
		--threads "$THREADS" --quiet ${SERVER_ARGS:-} >"$TMP/out" 2>"$TMP/log" &
	PID=$!
	URL=$("$ROOT/scripts/cuboidd-url.sh" "$TMP/out" "$PID" "$TMP/log") || exit 1
	echo "run.sh: cuboidd $URL, --threads $THREADS ${SERVER_ARGS:-}"
fi

WRK_THREADS=$CONNS
[ "$WRK_THREADS" -gt 2 ] && WRK_THREADS=2
echo "run.sh: wrk -t$WRK_THREADS -c$CONNS -d${DURATION}s, ${W:-512}x${H:-512} ${ALGO:-cuboid} ${FORMAT:-png}"
# Warm-up: page the volume in and start the pools before timing.
curl -s -o /dev/null "$URL/render?w=64&h=64" 2>/dev/null || true
wrk -t"$WRK_THREADS" -c"$CONNS" -d"${DURATION}s" --timeout 30s \
	-s "$ROOT/tests/load/viewpoints.lua" "$URL" >"$TMP/wrk" 2>&1 || true
sed -n '/^frames\/s/,$p' "$TMP/wrk"
result=$(grep '^RESULT' "$TMP/wrk" || true)
[ -n "$result" ] || { cat "$TMP/wrk" >&2; exit 1; }
rc=0
case "$result" in *" non2xx=0 socket_errors=0"*) ;; *) rc=1 ;; esac
case "$result" in *" requests=0 "*) rc=1 ;; esac

if [ -n "$PID" ]; then
	kill -TERM "$PID"
	src=0
	wait "$PID" || src=$?
	PID=""
	[ "$src" -eq 0 ] || { echo "run.sh: cuboidd exited $src" >&2; rc=1; }
fi
exit "$rc"
