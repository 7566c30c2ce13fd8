#!/bin/bash
# Issue 17: three cuboidd replicas behind HAProxy (scripts/cluster.sh, the
# shipped deploy/haproxy.cfg) on loopback, 12 small volumes so that the
# volume hash spreads them. Asserts:
#   - a frame through the proxy, over HTTP and over TLS (a self-signed
#     certificate for 127.0.0.1, verified), is byte-identical to the same
#     frame from each replica directly, and so is the viewer's page;
#   - a repeated frame is served by HAProxy's cache: the replicas' frame
#     counters (/metrics) move by 1 for the first request and not at all
#     for the repeats, and If-None-Match gets 304 from the cache;
#   - under wrk (every request a new view): kill -9 of the busiest replica,
#     its restart on the same port (it rejoins: HAProxy sees it UP and its
#     frame counter moves again), then SIGTERM of the busiest other one
#     (it drains, HAProxy takes it out on its /readyz 503, it exits
#     "stopped"): wrk
#     counts 0 non-2xx answers and 0 socket errors; the restarted replica
#     exits 0 on SIGINT and no replica log holds a sanitizer report.
# No timing asserts: every wait is a bounded poll.
set -eu
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
BUILD=${BUILD:-build}
case "$BUILD" in /*) ;; *) BUILD="$ROOT/$BUILD" ;; esac
for c in haproxy wrk curl openssl; do
	command -v "$c" >/dev/null || { echo "cluster.sh: $c is not installed (scripts/deps.sh)" >&2; exit 1; }
done
TMP=$(mktemp -d /tmp/cuboid-e2e-cluster.XXXXXX)
CLUSTER=""
RESTARTED=""
WRK=""
cleanup() {
	trap - EXIT
	for p in $WRK $RESTARTED; do
		kill -INT "$p" 2>/dev/null || true
		wait "$p" 2>/dev/null || true
	done
	if [ -n "$CLUSTER" ]; then
		kill -TERM "$CLUSTER" 2>/dev/null || true
		wait "$CLUSTER" 2>/dev/null || true
	fi
	rm -rf "$TMP"
}
trap cleanup EXIT
trap 'exit 1' INT TERM
fail() {
	echo "cluster.sh: FAIL: $*" >&2
	for f in "$TMP"/cluster/*.log; do [ -f "$f" ] && { echo "== $f" >&2; tail -5 "$f" >&2; }; done
	exit 1
}
# Polls a command (up to $1 tenths of a second) until it succeeds.
until_ok() {
	n=$1
	shift
	i=0
	while ! "$@"; do
		i=$((i + 1))
		[ $i -lt "$n" ] || return 1
		sleep 0.1
	done
}

mkdir -p "$TMP/vols"
[ -x "$BUILD/cuboid-phantom" ] || make -C "$ROOT" --no-print-directory "$BUILD/cuboid-phantom" >/dev/null
"$BUILD/cuboid-phantom" shells 64 "$TMP/vols/v1_64x64x64_uint8.raw" >/dev/null
VOLS=v1
for i in $(seq 2 12); do
	cp "$TMP/vols/v1_64x64x64_uint8.raw" "$TMP/vols/v${i}_64x64x64_uint8.raw"
	VOLS="$VOLS,v$i"
done
# A 5-s drain: HAProxy needs two failed checks 1 s apart (about 2 s) to
# take a replica out; the margin is for a busy machine.
FLAGS="--quiet --threads 1 --drain-ms 5000"
openssl req -x509 -newkey rsa:2048 -nodes -days 2 -subj /CN=127.0.0.1 \
	-addext subjectAltName=IP:127.0.0.1 -keyout "$TMP/key.pem" -out "$TMP/cert.pem" 2>/dev/null
cat "$TMP/cert.pem" "$TMP/key.pem" >"$TMP/tls.pem"

# shellcheck disable=SC2086
TLS_CRT="$TMP/tls.pem" CLUSTER_DIR="$TMP/cluster" VOLUMES="$TMP/vols" BUILD="$BUILD" \
	"$ROOT/scripts/cluster.sh" 3 $FLAGS >"$TMP/out" 2>"$TMP/err" &
CLUSTER=$!
until_ok 1200 grep -q '^stats: ' "$TMP/out" ||
	{ cat "$TMP/err" >&2; fail "scripts/cluster.sh 3 did not come up in 120 s"; }
PROXY=$(sed -n 's/^cluster: //p' "$TMP/out")
STATS=$(sed -n 's/^stats: //p' "$TMP/out")
TLS=$(sed -n 's/^tls: //p' "$TMP/out")
[ -n "$TLS" ] || fail "no tls: line with TLS_CRT set"
mapfile -t RPID < <(sed -n 's/^replica: \([0-9]*\) .*/\1/p' "$TMP/out")
mapfile -t RURL < <(sed -n 's/^replica: [0-9]* //p' "$TMP/out")
[ "${#RURL[@]}" -eq 3 ] || fail "want 3 replica lines, got ${#RURL[@]}"
echo "cluster.sh: proxy $PROXY, replicas ${RURL[*]}"

# Frames a replica has rendered (all traversals), from its /metrics.
frames() {
	curl -s -m 10 "${1}metrics" | awk '/^cuboid_frames_total\{/ { s += $2 } END { print s + 0 }'
}
frames_all() {
	s=0
	for u in "${RURL[@]}"; do s=$((s + $(frames "$u"))); done
	echo "$s"
}
# HAProxy's status (UP, DOWN, ...) of server rN.
hastatus() {
	curl -s -m 5 --unix-socket "$STATS" 'http://x/;csv' | awk -F, -v s="$1" '$1 == "replicas" && $2 == s { print $18 }'
}
is_status() { [ "$(hastatus "$1")" = "$2" ]; }

# 1. The same bytes through the proxy and from every replica directly.
Q='render?volume=v3&w=96&h=80&az=33&el=-12&interp=linear'
code=$(curl -s -o "$TMP/proxy.png" -w '%{http_code}' "$PROXY$Q")
[ "$code" = 200 ] || fail "proxy frame: HTTP $code"
code=$(curl -s --cacert "$TMP/cert.pem" -o "$TMP/tls.png" -w '%{http_code}' "$TLS$Q")
[ "$code" = 200 ] || fail "frame over TLS: HTTP $code"
for i in 0 1 2; do
	curl -s -o "$TMP/direct$i.png" "${RURL[$i]}$Q"
	cmp -s "$TMP/proxy.png" "$TMP/direct$i.png" || fail "proxy frame differs from r$((i + 1))'s"
	cmp -s "$TMP/tls.png" "$TMP/direct$i.png" || fail "TLS frame differs from r$((i + 1))'s"
done
curl -s -o "$TMP/page.direct" "${RURL[0]}"
curl -s --cacert "$TMP/cert.pem" -o "$TMP/page.tls" "$TLS"
grep -q '<html' "$TMP/page.direct" || fail "no viewer page at ${RURL[0]}"
cmp -s "$TMP/page.direct" "$TMP/page.tls" || fail "the viewer page over TLS differs from direct"
echo "cluster.sh: the frame through HAProxy (HTTP and TLS) is byte-identical to each replica's; the viewer page too"

# 2. Repeats from the cache: a new frame renders once, its repeats never.
Q='render?volume=v5&w=64&h=64&az=123&el=7'
f0=$(frames_all)
etag=$(curl -s -D - -o /dev/null "$PROXY$Q" | tr -d '\r' | sed -n 's/^[Ee][Tt][Aa][Gg]: //p')
[ -n "$etag" ] || fail "no ETag on a frame through the proxy"
f1=$(frames_all)
[ "$f1" -eq $((f0 + 1)) ] || fail "first request of a new frame: counters $f0 -> $f1, want +1"
for _ in 1 2 3 4 5; do
	curl -s -o "$TMP/again.png" "$PROXY$Q"
done
code=$(curl -s -o /dev/null -w '%{http_code}' -H "If-None-Match: $etag" "$PROXY$Q")
[ "$code" = 304 ] || fail "If-None-Match through the proxy: HTTP $code, want 304"
f2=$(frames_all)
[ "$f2" -eq "$f1" ] || fail "5 repeats and a revalidation rendered $((f2 - f1)) frames, want 0 (cache)"
echo "cluster.sh: 5 repeats and a 304 from HAProxy's cache, 0 frames rendered"

# 3. Under load: kill -9, restart, drain.
W=64 H=64 VOLUME=$VOLS wrk -t2 -c8 -d300s --timeout 30s \
	-s "$ROOT/tests/load/viewpoints.lua" "${PROXY%/}" >"$TMP/wrk" 2>&1 &
WRK=$!
# The replica (index) whose counter moved most over 2 s, among "$@".
busiest() {
	declare -A a
	for i in "$@"; do a[$i]=$(frames "${RURL[$i]}"); done
	sleep 2
	best=-1 bestd=-1
	for i in "$@"; do
		d=$(($(frames "${RURL[$i]}") - a[$i]))
		[ "$d" -gt "$bestd" ] && best=$i bestd=$d
	done
	[ "$bestd" -gt 0 ] || best=-1
	echo "$best"
}
k=$(busiest 0 1 2)
[ "$k" -ge 0 ] || fail "no replica rendered anything in 2 s under wrk"
kill -9 "${RPID[$k]}"
echo "cluster.sh: kill -9 r$((k + 1)) (pid ${RPID[$k]}) under load"
until_ok 300 is_status "r$((k + 1))" DOWN || fail "HAProxy never marked the killed r$((k + 1)) DOWN"
sleep 2 # load on the other two alone

port=${RURL[$k]##*:}
port=${port%/}
: >"$TMP/restart.out"
# shellcheck disable=SC2086
"$BUILD/cuboidd" --listen 127.0.0.1 --port "$port" --volumes "$TMP/vols" --web "$ROOT/web" $FLAGS \
	>"$TMP/restart.out" 2>"$TMP/restart.log" &
RESTARTED=$!
"$ROOT/scripts/cuboidd-url.sh" "$TMP/restart.out" "$RESTARTED" "$TMP/restart.log" >/dev/null ||
	fail "r$((k + 1)) did not restart on port $port"
until_ok 300 is_status "r$((k + 1))" UP || fail "restarted r$((k + 1)) never came back UP in HAProxy"
r0=$(frames "${RURL[$k]}")
moved() { [ "$(frames "${RURL[$k]}")" -gt "$r0" ]; }
until_ok 300 moved || fail "restarted r$((k + 1)) is UP but renders nothing"
echo "cluster.sh: r$((k + 1)) restarted, UP again and rendering ($r0 -> $(frames "${RURL[$k]}") frames)"

others=()
for i in 0 1 2; do [ "$i" -ne "$k" ] && others+=("$i"); done
d=$(busiest "${others[@]}")
[ "$d" -ge 0 ] || fail "neither r$((others[0] + 1)) nor r$((others[1] + 1)) rendered anything in 2 s"
kill -TERM "${RPID[$d]}"
echo "cluster.sh: SIGTERM r$((d + 1)) (pid ${RPID[$d]}) under load: drains 5 s"
gone() { ! kill -0 "${RPID[$d]}" 2>/dev/null; }
until_ok 600 gone || fail "r$((d + 1)) still running 60 s after SIGTERM"
grep -q 'draining for 5000 ms' "$TMP/cluster/r$((d + 1)).log" || fail "r$((d + 1)) did not drain"
grep -q 'cuboidd: stopped' "$TMP/cluster/r$((d + 1)).log" || fail "r$((d + 1)) did not stop cleanly"
until_ok 300 is_status "r$((d + 1))" DOWN || fail "HAProxy never marked the drained r$((d + 1)) DOWN"
# ... and took it out on its /readyz 503 (Layer7), while it still served,
# not on a refused connection (Layer4) once it had stopped.
grep -q "replicas/r$((d + 1)) is DOWN, reason: Layer7 wrong status, code: 503" "$TMP/cluster/haproxy.log" ||
	fail "HAProxy did not take the draining r$((d + 1)) out on /readyz 503: $(grep "r$((d + 1)) is DOWN" "$TMP/cluster/haproxy.log")"
sleep 2 # load on the remaining two

kill -INT "$WRK"
wait "$WRK" || true
WRK=""
sed -n '/^frames\/s/,$p' "$TMP/wrk"
result=$(grep '^RESULT' "$TMP/wrk" || true)
[ -n "$result" ] || { cat "$TMP/wrk" >&2; fail "no RESULT line from wrk"; }
case "$result" in *" requests=0 "*) fail "wrk sent no request" ;; esac
case "$result" in *" non2xx=0 socket_errors=0"*) ;; *) fail "requests failed: $result" ;; esac
echo "cluster.sh: kill -9, restart and drain under load: 0 failed requests"

# The restarted replica stops cleanly, and no replica logged a sanitizer
# report (make test-asan / test-tsan run this test too).
kill -INT "$RESTARTED"
rc=0
wait "$RESTARTED" || rc=$?
RESTARTED=""
[ "$rc" -eq 0 ] || fail "restarted replica exited $rc on SIGINT"
if grep -l -E 'Sanitizer|runtime error' "$TMP"/cluster/r*.log "$TMP/restart.log" >&2; then
	fail "sanitizer report in the replica logs above"
fi
