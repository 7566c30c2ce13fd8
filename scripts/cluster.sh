#!/bin/bash
# Starts N cuboidd replicas and HAProxy in front of them, all on loopback,
# and runs until Ctrl-C or SIGTERM, which stop everything.
#
#   scripts/cluster.sh N [cuboidd flags...]       (make cluster: N=3)
#   environment: BUILD (build), VOLUMES (volumes), WEB (web),
#                CLUSTER_DIR (a fresh temp dir: config, logs, stats socket),
#                BALANCE (replaces the template's "balance url_param
#                volume", e.g. roundrobin), NOCACHE=1 (no HAProxy cache):
#                for docs/SCALING.md's comparisons; TLS_CRT (a PEM with
#                certificate and key: HAProxy also listens with TLS on a
#                second port, printed as "tls: https://127.0.0.1:PORT/")
#
# Each replica runs `cuboidd --listen 127.0.0.1 --port 0 --volumes VOLUMES
# --web WEB` plus the given flags (a later flag wins) and picks a free port;
# HAProxy (deploy/haproxy.cfg, filled in) listens on a free loopback port.
# Once every replica answers /readyz 200 and HAProxy sees them all UP it
# prints, and nothing else on stdout:
#   cluster: http://127.0.0.1:PORT/
#   replica: PID http://127.0.0.1:PORT/        (one per replica, r1..rN)
#   tls: https://127.0.0.1:PORT/               (only with TLS_CRT)
#   stats: SOCKET                              (HAProxy's CSV: 'http://x/;csv')
# A replica that dies is left dead (that is what the tests do to them);
# the cluster stops when HAProxy does or on a signal.
set -eu
N=${1:-}
case "$N" in '' | *[!0-9]* | 0) echo "usage: scripts/cluster.sh N [cuboidd flags...]" >&2; exit 2 ;; esac
shift
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BUILD=${BUILD:-build}
case "$BUILD" in /*) ;; *) BUILD="$ROOT/$BUILD" ;; esac
BIN="$BUILD/cuboidd"
[ -x "$BIN" ] || { echo "cluster.sh: $BIN not built (run make)" >&2; exit 1; }
command -v haproxy >/dev/null || { echo "cluster.sh: haproxy is not installed (scripts/deps.sh)" >&2; exit 1; }
VOLUMES=${VOLUMES:-$ROOT/volumes}
WEB=${WEB:-$ROOT/web}
[ -d "$VOLUMES" ] || { echo "cluster.sh: no $VOLUMES/ (run scripts/make-volumes.sh)" >&2; exit 1; }
if [ -n "${CLUSTER_DIR:-}" ]; then
	DIR=$CLUSTER_DIR
	OWN_DIR=0
	mkdir -p "$DIR"
else
	DIR=$(mktemp -d /tmp/cuboid-cluster.XXXXXX)
	OWN_DIR=1
fi

PIDS=""
HAPROXY=""
cleanup() {
	trap - EXIT INT TERM
	# HAProxy first, so no new request reaches a replica; then the
	# replicas with SIGINT: nothing is routed to them any more, so no
	# drain is needed.
	if [ -n "$HAPROXY" ]; then
		kill -TERM "$HAPROXY" 2>/dev/null || true
		wait "$HAPROXY" 2>/dev/null || true
	fi
	for p in $PIDS; do kill -INT "$p" 2>/dev/null || true; done
	for p in $PIDS; do wait "$p" 2>/dev/null || true; done
	[ "$OWN_DIR" = 1 ] && rm -rf "$DIR"
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM

# Polls (at most ~60 s) until URL answers 200.
wait_200() {
	i=0
	while [ $i -lt 600 ]; do
		[ "$(curl -s -o /dev/null -m 2 -w '%{http_code}' "$1" || true)" = 200 ] && return 0
		sleep 0.1
		i=$((i + 1))
	done
	echo "cluster.sh: $1 never answered 200" >&2
	return 1
}

servers=""
urls=""
for i in $(seq 1 "$N"); do
	: >"$DIR/r$i.out"
	"$BIN" --listen 127.0.0.1 --port 0 --volumes "$VOLUMES" --web "$WEB" "$@" \
		>"$DIR/r$i.out" 2>"$DIR/r$i.log" &
	pid=$!
	PIDS="$PIDS $pid"
	url=$("$ROOT/scripts/cuboidd-url.sh" "$DIR/r$i.out" "$pid" "$DIR/r$i.log")/ ||
		{ echo "cluster.sh: replica r$i did not start" >&2; exit 1; }
	hostport=${url#http://}
	hostport=${hostport%/}
	servers="$servers	server r$i $hostport
"
	urls="$urls$pid $url
"
done
for u in $(printf '%s' "$urls" | cut -d' ' -f2); do wait_200 "${u}readyz"; done

# A free loopback port for HAProxy: a random one not listened on; if
# another process takes it first, HAProxy fails to bind and the next try
# picks another.
STATS="$DIR/stats.sock"
tries=0
while :; do
	tries=$((tries + 1))
	[ $tries -le 20 ] || { echo "cluster.sh: no free port for haproxy" >&2; cat "$DIR/haproxy.log" >&2; exit 1; }
	port=$(shuf -i 20000-59999 -n 1)
	tls_port=$((port + 1))
	[ -z "$(ss -Htln "sport = :$port or sport = :$tls_port")" ] || continue
	tls_bind=""
	[ -n "${TLS_CRT:-}" ] && tls_bind="	bind 127.0.0.1:$tls_port ssl crt $TLS_CRT alpn h2,http/1.1"
	awk -v bind="127.0.0.1:$port" -v servers="$servers" -v stats="$STATS" \
		-v balance="${BALANCE:-}" -v nocache="${NOCACHE:-}" -v tls="$tls_bind" '
		/^@SERVERS@$/ { printf "%s", servers; next }
		/^@TLS_BIND@$/ { if (tls != "") print tls; next }
		balance != "" && /^\tbalance / { print "\tbalance " balance; next }
		nocache != "" && /^\thttp-(request|response) cache-/ { next }
		{ gsub(/@BIND@/, bind); gsub(/@STATS@/, stats); print }' \
		"$ROOT/deploy/haproxy.cfg" >"$DIR/haproxy.cfg"
	rm -f "$STATS"
	haproxy -db -f "$DIR/haproxy.cfg" >"$DIR/haproxy.log" 2>&1 &
	HAPROXY=$!
	# Up when its stats socket answers; a bind failure exits at once.
	t=0
	while [ $t -lt 100 ] && kill -0 "$HAPROXY" 2>/dev/null; do
		curl -s -o /dev/null --unix-socket "$STATS" 'http://x/;csv' && break
		sleep 0.1
		t=$((t + 1))
	done
	if kill -0 "$HAPROXY" 2>/dev/null; then break; fi
	wait "$HAPROXY" 2>/dev/null || true
	HAPROXY=""
done

# Every replica UP in HAProxy's own view (its checks), not only ours.
t=0
while :; do
	up=$(curl -s --unix-socket "$STATS" 'http://x/;csv' | awk -F, '$1 == "replicas" && $2 ~ /^r[0-9]+$/ && $18 == "UP"' | wc -l)
	[ "$up" -eq "$N" ] && break
	t=$((t + 1))
	[ $t -lt 600 ] || { echo "cluster.sh: HAProxy sees $up of $N replicas UP" >&2; cat "$DIR/haproxy.log" >&2; exit 1; }
	kill -0 "$HAPROXY" 2>/dev/null || { cat "$DIR/haproxy.log" >&2; exit 1; }
	sleep 0.1
done
wait_200 "http://127.0.0.1:$port/readyz"

echo "cluster: http://127.0.0.1:$port/"
printf '%s' "$urls" | sed 's/^/replica: /'
[ -n "${TLS_CRT:-}" ] && echo "tls: https://127.0.0.1:$tls_port/"
echo "stats: $STATS"
echo "cluster.sh: $N replicas behind HAProxy; Ctrl-C stops (files in $DIR)" >&2
# Until HAProxy exits or a signal ends it (the trap then cleans up).
rc=0
wait "$HAPROXY" || rc=$?
HAPROXY=""
echo "cluster.sh: haproxy exited $rc" >&2
exit 1
