#!/bin/sh
# Soak test of cuboidd: wrk at saturation for DURATION seconds, in segments
# (SEGMENT, default 60 s: one p99 per minute), every request a new viewpoint
# and a rotating mix of cuboid, pixel and tiled order, nearest and trilinear,
# PNG and JPEG (soak.lua). Samples the server's RSS (VmRSS of
# /proc/PID/status) and the load average every 10 s.
#
#   tests/load/soak.sh [DURATION_S]          (default 600)
#
# Pass: no unexpected answer (every non-2xx is one, and socket errors too:
# at saturation with the default queue there is no 503), RSS growth under
# RSS_MAX_PCT (2) % from the end of the first segment to the end, the last
# segment's p99 at most P99_MAX_RATIO (1.5) times the first's, and a clean
# exit 0 on SIGTERM. Prints a table per segment and one line
#   SOAK duration_s=.. requests=.. ... result=PASS|FAIL
# and exits 1 on FAIL.
#
# Environment: CONNS (8 connections: 4 per core of a 2-core machine keeps
# every worker busy and a few frames queued), SEGMENT, THREADS (online
# cores), W, H (256: enough requests per minute for a steady p99 on two
# cores), MIX (soak.lua), SERVER_ARGS, VOLUMES (a directory;
# default: the 256^3 shells phantom), OUT (also write the report there).
set -eu
DURATION=${1:-600}
SEGMENT=${SEGMENT:-60}
CONNS=${CONNS:-8}
RSS_MAX_PCT=${RSS_MAX_PCT:-2}
P99_MAX_RATIO=${P99_MAX_RATIO:-1.5}
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
BUILD=${BUILD:-build}
case "$BUILD" in /*) ;; *) BUILD="$ROOT/$BUILD" ;; esac
command -v wrk >/dev/null || { echo "soak.sh: wrk is not installed (apt-get install wrk)" >&2; exit 1; }
[ "$SEGMENT" -ge 1 ] && [ "$DURATION" -ge "$SEGMENT" ] || { echo "soak.sh: need DURATION >= SEGMENT >= 1" >&2; exit 2; }
NSEG=$((DURATION / SEGMENT))

TMP=$(mktemp -d /tmp/cuboid-soak.XXXXXX)
PID=""
SAMPLER=""
cleanup() {
	[ -n "$SAMPLER" ] && kill "$SAMPLER" 2>/dev/null || true
	if [ -n "$PID" ] && kill -0 "$PID" 2>/dev/null; then
		kill -KILL "$PID" 2>/dev/null || true
		wait "$PID" 2>/dev/null || true
	fi
	rm -rf "$TMP"
}
trap cleanup EXIT INT TERM

if [ -z "${VOLUMES:-}" ]; then
	VOLUMES="$TMP/vols"
	mkdir -p "$VOLUMES"
	src="$ROOT/volumes/shells_256x256x256_uint8.raw"
	if [ -s "$src" ]; then
		ln -s "$src" "$VOLUMES/"
	else
		[ -x "$BUILD/cuboid-phantom" ] ||
			make -C "$ROOT" --no-print-directory BUILD="$BUILD" "$BUILD/cuboid-phantom" >/dev/null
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

rss_kb() { sed -n 's/^VmRSS:[[:space:]]*\([0-9]*\) kB/\1/p' "/proc/$PID/status" 2>/dev/null || echo 0; }
load1() { cut -d' ' -f1 /proc/loadavg; }

# RSS and load every 10 s, for the record (bounded: at most the run's
# length plus a minute of samples).
(
	n=0
	max=$((DURATION / 10 + 6))
	t0=$(date +%s)
	while [ $n -lt $max ] && kill -0 "$PID" 2>/dev/null; do
		echo "$(($(date +%s) - t0)) $(rss_kb) $(load1)" >>"$TMP/samples"
		n=$((n + 1))
		sleep 10
	done
) &
SAMPLER=$!

report() { echo "$*"; [ -n "${OUT:-}" ] && echo "$*" >>"$OUT"; return 0; }
[ -n "${OUT:-}" ] && : >"$OUT"
report "soak.sh: cuboidd $URL --threads $THREADS ${SERVER_ARGS:-}; wrk -t2 -c$CONNS, $NSEG x ${SEGMENT}s, ${W:-256}x${H:-256}, mix ${MIX:-cuboid,pixel,tiled,cuboid}"
report "soak.sh: $(nproc) cores, load average at start $(cut -d' ' -f1-3 /proc/loadavg)"
report "segment  requests  frames/s  p50_ms  p99_ms  max_ms  non2xx  sockerr  rss_kb  load1"
curl -s -o /dev/null "$URL/render?w=64&h=64" 2>/dev/null || true
total=0
errors=0
seg=1
rss_first=0
p99_first=0
while [ $seg -le $NSEG ]; do
	SEED=$((seg * 100003)) W=${W:-256} H=${H:-256} wrk -t2 -c"$CONNS" -d"${SEGMENT}s" \
		--timeout 30s -s "$ROOT/tests/load/soak.lua" "$URL" >"$TMP/wrk.$seg" 2>&1 || true
	line=$(grep '^RESULT' "$TMP/wrk.$seg" || true)
	[ -n "$line" ] || { cat "$TMP/wrk.$seg" >&2; echo "soak.sh: wrk gave no result" >&2; exit 1; }
	get() { echo "$line" | sed -n "s/.* $1=\([^ ]*\).*/\1/p"; }
	req=$(get requests) fps=$(get frames_per_s) p50=$(get p50_ms) p99=$(get p99_ms)
	mx=$(get max_ms) bad=$(get non2xx) sock=$(get socket_errors)
	rss=$(rss_kb)
	total=$((total + req))
	errors=$((errors + bad + sock))
	[ $seg -eq 1 ] && rss_first=$rss && p99_first=$p99
	p99_last=$p99
	rss_last=$rss
	report "$(printf '%7d %9d %9s %7s %7s %7s %7d %8d %7d  %s' "$seg" "$req" "$fps" "$p50" "$p99" "$mx" "$bad" "$sock" "$rss" "$(load1)")"
	seg=$((seg + 1))
done

# The server's own count of error answers must agree (wrk counts only
# status >= 400; the server sees every one it sent), except 499: wrk
# ends each segment by closing its connections with frames in flight,
# which the server logs as "client closed" - at most CONNS per segment.
stats=$(curl -s "$URL/stats")
srv_errors=$(echo "$stats" | sed -n 's/.*"errors_by_status":{\([^}]*\)}.*/\1/p')
n499=$(echo "$srv_errors" | sed -n 's/.*"499":\([0-9]*\).*/\1/p')
n499=${n499:-0}
srv_errors=$(echo "$srv_errors" | sed 's/"499":[0-9]*,\{0,1\}//; s/,$//')
kill "$SAMPLER" 2>/dev/null || true
wait "$SAMPLER" 2>/dev/null || true
SAMPLER=""
kill -TERM "$PID"
rc=0
wait "$PID" || rc=$?
PID=""

growth=$(awk -v a="$rss_first" -v b="$rss_last" 'BEGIN { g = 999; if (a > 0) g = (b - a) * 100 / a; printf "%.2f", g }')
ratio=$(awk -v a="$p99_first" -v b="$p99_last" 'BEGIN { r = 999; if (a > 0) r = b / a; printf "%.2f", r }')
result=PASS
why=""
[ "$errors" -eq 0 ] || { result=FAIL; why="$why errors=$errors"; }
[ -z "$srv_errors" ] || { result=FAIL; why="$why server_errors={$srv_errors}"; }
[ "$n499" -le $((NSEG * CONNS)) ] || { result=FAIL; why="$why client_closed=$n499"; }
awk -v g="$growth" -v m="$RSS_MAX_PCT" 'BEGIN { exit !(g < m) }' || { result=FAIL; why="$why rss_growth=${growth}%"; }
awk -v r="$ratio" -v m="$P99_MAX_RATIO" 'BEGIN { exit !(r <= m) }' || { result=FAIL; why="$why p99_ratio=$ratio"; }
[ "$rc" -eq 0 ] || { result=FAIL; why="$why exit=$rc"; }
report "soak.sh: RSS samples (s kB load1): $(tr '\n' ';' <"$TMP/samples" 2>/dev/null)"
report "soak.sh: load average at end $(cut -d' ' -f1-3 /proc/loadavg)"
report "SOAK duration_s=$((NSEG * SEGMENT)) requests=$total errors=$errors segment_end_499=$n499 rss_first_kb=$rss_first rss_end_kb=$rss_last rss_growth_pct=$growth p99_first_ms=$p99_first p99_last_ms=$p99_last p99_ratio=$ratio exit=$rc result=$result${why:+ ($why )}"
[ "$result" = PASS ]
