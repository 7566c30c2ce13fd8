#!/bin/bash
# The measurements of docs/SCALING.md, on this machine: prints each table
# with the command that made it.
#
#   bench/cluster.sh [RUNS] [SECONDS]      (defaults 5 runs of 5 s each)
#   environment: BUILD (build), SIZE (volume side, 128), W/H (frame, 128),
#                CONNS (wrk connections, 4), ONLY (1, 2 or 3: that part)
#
# 1. the proxy's cost: 1 replica, direct against through HAProxy (no
#    cache hits: every request a new view), runs interleaved in pairs,
#    medians and the median of the pairs' ratios (on a shared machine the
#    load moves between pairs more than within one);
# 2. balance url_param volume (consistent) against roundrobin, 3 replicas,
#    12 volumes, new views; frames/s and how the frames spread;
# 3. HAProxy's cache for orbiting viewers (az steps of STEP, el 20): hit
#    rate = 1 - frames rendered / requests answered.
set -eu
RUNS=${1:-5}
SECS=${2:-5}
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BUILD=${BUILD:-build}
case "$BUILD" in /*) ;; *) BUILD="$ROOT/$BUILD" ;; esac
SIZE=${SIZE:-128}
export W=${W:-128} H=${H:-128}
CONNS=${CONNS:-4}
LUA="$ROOT/tests/load/viewpoints.lua"
TMP=$(mktemp -d /tmp/cuboid-bench-cluster.XXXXXX)
CLS=""
cleanup() {
	stop
	rm -rf "$TMP"
}
trap cleanup EXIT
trap 'exit 1' INT TERM

mkdir -p "$TMP/vols"
"$BUILD/cuboid-phantom" shells "$SIZE" "$TMP/vols/v1_${SIZE}x${SIZE}x${SIZE}_uint8.raw" >/dev/null
VOLS=v1
for i in $(seq 2 12); do
	cp "$TMP/vols/v1_${SIZE}x${SIZE}x${SIZE}_uint8.raw" "$TMP/vols/v${i}_${SIZE}x${SIZE}x${SIZE}_uint8.raw"
	VOLS="$VOLS,v$i"
done

# start NAME N [env assignments...]: a cluster of N replicas (default
# flags) in $TMP/NAME; then proxy NAME is its URL, replicas NAME its
# replicas' URLs (one a line). Several may run at once: an idle one costs
# nothing, so runs of two set-ups can alternate.
start() {
	name=$1 n=$2
	shift 2
	mkdir -p "$TMP/$name"
	: >"$TMP/$name.out" # now: an earlier cluster's lines must not be read
	env "$@" CLUSTER_DIR="$TMP/$name" VOLUMES="$TMP/vols" BUILD="$BUILD" \
		"$ROOT/scripts/cluster.sh" "$n" --quiet >"$TMP/$name.out" 2>"$TMP/$name.err" &
	CLS="$CLS $!"
	i=0
	until grep -q '^stats: ' "$TMP/$name.out"; do
		i=$((i + 1))
		[ $i -lt 1200 ] || { cat "$TMP/$name.err" >&2; exit 1; }
		sleep 0.1
	done
}
proxy() { sed -n 's/^cluster: //p' "$TMP/$1.out"; }
replicas() { sed -n 's/^replica: [0-9]* //p' "$TMP/$1.out"; }
stop() {
	for c in $CLS; do kill -TERM "$c" 2>/dev/null || true; done
	for c in $CLS; do wait "$c" 2>/dev/null || true; done
	CLS=""
}
frames() {
	curl -s "${1}metrics" | awk '/^cuboid_frames_total\{/ { s += $2 } END { print s + 0 }'
}
# wrk URL [env...]: prints "frames/s requests" of one run.
run() {
	url=$1
	shift
	t=2
	[ "$CONNS" -lt 2 ] && t=1
	env "$@" wrk -t$t -c"$CONNS" -d"${SECS}s" --timeout 30s -s "$LUA" "${url%/}" >"$TMP/wrk" 2>&1 || true
	r=$(grep '^RESULT' "$TMP/wrk") || { cat "$TMP/wrk" >&2; exit 1; }
	case "$r" in *" non2xx=0 socket_errors=0"*) ;; *) echo "bench: failed requests: $r" >&2 ;; esac
	echo "$r" | sed 's/.*frames_per_s=\([0-9.]*\).* requests=\([0-9]*\).*/\1 \2/'
}
median() { sort -n | awk '{ a[NR] = $1 } END { print (NR % 2) ? a[(NR + 1) / 2] : (a[NR / 2] + a[NR / 2 + 1]) / 2 }'; }

echo "# bench/cluster.sh $RUNS $SECS: ${SIZE}^3 shells, ${W}x${H} PNG, wrk -t2 -c$CONNS -d${SECS}s, $(nproc) cores"
echo
part() { [ -z "${ONLY:-}" ] || [ "$ONLY" = "$1" ]; }
if part 1; then
echo "## 1. The proxy's cost (1 replica, new views, NOCACHE=1)"
start one 1 NOCACHE=1
P=$(proxy one)
D=$(replicas one)
run "$P" VOLUME=v1 >/dev/null # warm-up
: >"$TMP/d"
: >"$TMP/p"
for _ in $(seq 1 "$RUNS"); do
	run "$D" VOLUME=v1 | cut -d' ' -f1 >>"$TMP/d"
	run "$P" VOLUME=v1 | cut -d' ' -f1 >>"$TMP/p"
done
stop
d=$(median <"$TMP/d")
p=$(median <"$TMP/p")
echo "| path | runs (frames/s) | median |"
echo "| --- | --- | --- |"
echo "| direct | $(tr '\n' ' ' <"$TMP/d")| $d |"
echo "| HAProxy | $(tr '\n' ' ' <"$TMP/p")| $p |"
echo "proxy/direct: of the medians $(awk -v a="$p" -v b="$d" 'BEGIN { printf "%.3f", a / b }'), median of the pairs' ratios $(paste "$TMP/p" "$TMP/d" | awk '{ print $1 / $2 }' | median)"
echo
fi

if part 2; then
echo "## 2. Hashing on volume= against round robin (3 replicas, 12 volumes, new views, NOCACHE=1)"
echo "| balance | runs (frames/s) | median | frames per replica (all runs) |"
echo "| --- | --- | --- | --- |"
start hash 3 NOCACHE=1
start rr 3 NOCACHE=1 BALANCE=roundrobin
for c in hash rr; do
	run "$(proxy $c)" VOLUME="$VOLS" >/dev/null
	: >"$TMP/$c.fps"
done
for _ in $(seq 1 "$RUNS"); do
	for c in hash rr; do
		run "$(proxy $c)" VOLUME="$VOLS" | cut -d' ' -f1 >>"$TMP/$c.fps"
	done
done
for c in hash rr; do
	spread=""
	for u in $(replicas $c); do spread="$spread $(frames "$u")"; done
	label="url_param volume (hash-balance-factor 150)"
	[ $c = rr ] && label=roundrobin
	echo "| $label | $(tr '\n' ' ' <"$TMP/$c.fps")| $(median <"$TMP/$c.fps") |$spread |"
done
echo "hash/roundrobin: median of the pairs' ratios $(paste "$TMP/hash.fps" "$TMP/rr.fps" | awk '{ print $1 / $2 }' | median)"
stop
echo
fi

if part 3; then
echo "## 3. HAProxy's cache, orbiting viewers (1 replica, volume v1, el 20)"
# orbit URL START STEP LAPS: one viewer, one request at a time, az from
# START in STEP degree steps, LAPS times round.
orbit() {
	n=$((360 / $3 * $4))
	for j in $(seq 0 $((n - 1))); do
		curl -s -o /dev/null "${1}render?volume=v1&w=$W&h=$H&el=20&az=$((($2 + j * $3) % 360))"
	done
}
# drag URL N: one viewer dragging: N views at 0.01 degree resolution, as
# web/viewer.js sends them (none the same).
drag() {
	for j in $(seq 1 "$2"); do
		curl -s -o /dev/null "${1}render?volume=v1&w=$W&h=$H&el=20&az=$(awk -v j="$j" 'BEGIN { printf "%.2f", (j * 137.50776) % 360 }')"
	done
}
echo "| viewers | what each does | requests | frames rendered | hit rate | best possible (72 distinct views) |"
echo "| --- | --- | --- | --- | --- | --- |"
cache_case() {
	label=$1 req=$2 bound=$3
	shift 3
	start orbit 1
	P=$(proxy orbit)
	D=$(replicas orbit)
	f0=$(frames "$D")
	"$@"
	f=$(($(frames "$D") - f0))
	stop
	rm -rf "$TMP/orbit"
	echo "| $label | $req | $f | $(awk -v n="$req" -v f="$f" 'BEGIN { printf "%.1f %%", 100 * (1 - f / n) }') | $bound |"
}
one3() { orbit "$P" 0 5 3; }
# (waits for its viewers only: a bare wait would wait for the cluster too)
viewers() {
	pids=""
	for a in "$@"; do
		orbit "$P" "$a" 5 1 &
		pids="$pids $!"
	done
	for v in $pids; do wait "$v"; done
}
four() { viewers 0 90 180 270; }
lock() { viewers 0 0 0 0; }
drag1() { drag "$P" 216; }
cache_case "1 | 3 laps, 5 degree steps" 216 "66.7 %" one3
cache_case "4 | 1 lap each, 5 degree steps, starting 90 degrees apart" 288 "75.0 %" four
cache_case "4 | 1 lap each, 5 degree steps, in step (same start)" 288 "75.0 %" lock
cache_case "1 | drags (0.01 degree resolution, no view twice)" 216 "0 %" drag1
echo
echo "Saturation through the cache: wrk, VIEWS=orbit STEP=5 (72 views, all cached after the first lap)"
start orbit 1
r=$(run "$(proxy orbit)" VOLUME=v1 VIEWS=orbit STEP=5)
echo "frames/s ${r% *} ($(replicas orbit) rendered $(frames "$(replicas orbit)") of ${r#* })"
stop
fi
