#!/bin/sh
# Volumes changed while serving, under wrk load (issue 14): wrk renders
# volume a over 4 connections while this script replaces a (a new file
# renamed over it), adds and removes b, and asks for rescans, by
# POST /admin/reload and by SIGHUP, 8 rounds. Fails on any non-2xx answer
# or socket error, if a's frames did not change version (their ETag),
# if b is still listed after its removal, or if cuboidd does not exit 0
# (under ASan: a leak fails the exit). docs/SERVER.md, "Changing the
# volumes".
set -eu
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
BUILD=${BUILD:-build}
case "$BUILD" in /*) ;; *) BUILD="$ROOT/$BUILD" ;; esac
command -v wrk >/dev/null || { echo "reload-load.sh: wrk is not installed (scripts/deps.sh)" >&2; exit 1; }
TMP=$(mktemp -d /tmp/cuboid-reload.XXXXXX)
PID=""
WPID=""
cleanup() {
	[ -n "$WPID" ] && kill "$WPID" 2>/dev/null || true
	if [ -n "$PID" ] && kill -0 "$PID" 2>/dev/null; then
		kill -TERM "$PID" 2>/dev/null || true
		wait "$PID" 2>/dev/null || true
	fi
	rm -rf "$TMP"
}
trap cleanup EXIT INT TERM

VOLS="$TMP/vols"
mkdir -p "$VOLS"
"$BUILD/cuboid-phantom" shells 64 "$VOLS/a_64x64x64_uint8.raw" >/dev/null
"$BUILD/cuboid-phantom" ml 64 "$TMP/ml.raw" >/dev/null
"$BUILD/cuboid-phantom" shells 64 "$TMP/shells.raw" >/dev/null
echo "reload-load-token-$$" >"$TMP/token"
TOKEN=$(cat "$TMP/token")
: >"$TMP/out"
"$BUILD/cuboidd" --port 0 --volumes "$VOLS" --web "$ROOT/web" --threads 2 \
	--drain-ms 0 --admin-token-file "$TMP/token" --quiet \
	>"$TMP/out" 2>"$TMP/log" &
PID=$!
URL=$("$ROOT/scripts/cuboidd-url.sh" "$TMP/out" "$PID" "$TMP/log") || exit 1

etag() {
	curl -s -D - -o /dev/null "$URL/render?volume=a&w=64&h=64" |
		sed -n 's/^[Ee][Tt][Aa][Gg]: *\([^[:space:]]*\).*/\1/p'
}
reload() {
	code=$(curl -s -o /dev/null -w '%{http_code}' -X POST \
		-H "Authorization: Bearer $TOKEN" "$URL/admin/reload")
	[ "$code" = 202 ] || { echo "reload-load.sh: POST /admin/reload: $code" >&2; exit 1; }
}
tag0=$(etag)
[ -n "$tag0" ] || { echo "reload-load.sh: no ETag for volume a" >&2; exit 1; }

W=64 H=64 VOLUME=a wrk -t2 -c4 -d10s --timeout 30s \
	-s "$ROOT/tests/load/viewpoints.lua" "$URL" >"$TMP/wrk" 2>&1 &
WPID=$!
sleep 1
for round in 1 2 3 4 5 6 7 8; do
	# replace a: a new file renamed over the old one, as docs/SERVER.md
	# tells (a rescan never sees a half-written file)
	if [ $((round % 2)) -eq 1 ]; then src="$TMP/ml.raw"; else src="$TMP/shells.raw"; fi
	cp "$src" "$VOLS/.a.tmp"
	mv "$VOLS/.a.tmp" "$VOLS/a_64x64x64_uint8.raw"
	cp "$TMP/ml.raw" "$VOLS/.b.tmp"
	mv "$VOLS/.b.tmp" "$VOLS/b_64x64x64_uint8.raw"
	if [ $((round % 4)) -eq 0 ]; then kill -HUP "$PID"; else reload; fi
	sleep 0.4
	rm -f "$VOLS/b_64x64x64_uint8.raw"
	reload
	sleep 0.4
done
wait "$WPID" || true
WPID=""
sed -n '/^frames\/s/,$p' "$TMP/wrk"
result=$(grep '^RESULT' "$TMP/wrk" || true)
rc=0
case "$result" in *" non2xx=0 socket_errors=0"*) ;; *) echo "reload-load.sh: failed requests under reload: $result" >&2; rc=1 ;; esac
case "$result" in "" | *" requests=0 "*) echo "reload-load.sh: no requests" >&2; rc=1 ;; esac

# the last rescan done: a is the shells again (round 8), b gone
reload
i=0
while [ $i -lt 100 ]; do
	vols=$(curl -s "$URL/volumes")
	case "$vols" in *'"loading": 0'* | *'"loading":0'*) break ;; esac
	sleep 0.1
	i=$((i + 1))
done
case "$vols" in *'"name":"b"'* | *'"name": "b"'*) echo "reload-load.sh: b still listed after its removal" >&2; rc=1 ;; esac
tag1=$(etag)
[ -n "$tag1" ] && [ "$tag1" != "$tag0" ] || { echo "reload-load.sh: a's ETag did not change ($tag0 -> $tag1)" >&2; rc=1; }
kill -TERM "$PID"
src=0
wait "$PID" || src=$?
PID=""
[ "$src" -eq 0 ] || { echo "reload-load.sh: cuboidd exited $src" >&2; tail -20 "$TMP/log" >&2; rc=1; }
[ "$rc" -eq 0 ] && echo "reload-load.sh: 8 rounds of replace, add and remove (POST and SIGHUP) under wrk: 0 failed requests, a's frames changed version, b gone, clean exit"
exit "$rc"
