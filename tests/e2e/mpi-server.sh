#!/bin/sh
# cuboidd --mpi (docs/SCALING.md, "The server across MPI ranks"): real
# mpirun, real HTTP on loopback.
#   - `mpirun -n 2` and `-n 3` (oversubscribed: 2 cores here) of
#     `build/cuboidd --mpi` (which execs build/cuboidd-mpi) on a directory
#     of two raw volumes serve every frame of a set (views outside and
#     inside the volume, perspective and orthographic, pixel, tiled and
#     cuboid order, nearest and linear, mip, shading, iso, a TF; and the
#     real MRI volumes/ch2.nii.gz, NIfTI, when it is there) as the
#     same PNG bytes (cmp) as one `build/cuboidd` on the same directory,
#     and the same /volumes/NAME/histogram;
#   - /stats has an "mpi" object with every rank, each of which took part
#     in every frame and holds its slab and halo only: resident bytes at
#     most the whole volume's times (held + 1) / (nz + 2), at least its
#     own slab's share, and no more than ceil(nz / K) + 2 halo slices;
#     /metrics has the per-rank series;
#   - a frame that needs more halo than --mpi-halo is 422 naming the flag;
#     reloads are 409 (POST /admin/reload) or ignored (SIGHUP);
#   - idle, a worker rank uses under 20 % of a core;
#   - a worker stopped (SIGSTOP): the next frame is 503 naming the rank
#     within --mpi-timeout-ms + 1 s (+ slack), /readyz 503, /healthz 200,
#     and the whole job exits within timeout + 1 s + --drain-ms (+ slack);
#   - a worker stopped while no frame is asked for: the heartbeat fails
#     /readyz within 1 s + --mpi-timeout-ms (+ slack), and the job ends;
#   - a worker killed (kill -9): mpirun ends the whole job, rank 0
#     included, within a few seconds.
# Skips (exit 0) without mpirun or build/cuboidd-mpi, and under TSan.
set -eu
BUILD=${BUILD:-build}
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
case "$BUILD" in /*) ;; *) BUILD="$ROOT/$BUILD" ;; esac
# shellcheck source=scripts/mpi-env.sh
mpi_test=mpi-server.sh mpi_bin=cuboidd-mpi
. "$ROOT/scripts/mpi-env.sh"
TMP=$(mktemp -d /tmp/cuboid-mpi-server.XXXXXX)
PIDS=""
cleanup() {
	for p in $PIDS; do
		kill -CONT "$p" 2>/dev/null || true
		kill -9 "$p" 2>/dev/null || true
	done
	rm -rf "$TMP"
}
trap cleanup EXIT
trap 'exit 1' INT TERM
fail=0 checked=0 slabs=0
bad() {
	echo "FAIL: $*" >&2
	fail=$((fail + 1))
}
TIMEOUT_MS=2000 DRAIN_MS=500 HALO=7

VOLS="$TMP/vols"
mkdir -p "$VOLS"
"$BUILD/cuboid-phantom" shells 64 "$VOLS/shells_64x64x64_uint8.raw" >/dev/null
"$BUILD/cuboid-phantom" ml 48 "$VOLS/ml_48x48x48_uint8.raw" >/dev/null
# the real MRI when it is here (scripts/make-volumes.sh fetches it): NIfTI,
# so every rank loads it whole and then cuts its slab
NVOLS=2
if [ -f "$ROOT/volumes/ch2.nii.gz" ]; then
	ln -s "$ROOT/volumes/ch2.nii.gz" "$VOLS/ch2.nii.gz"
	NVOLS=3
fi
head -c 24 /dev/urandom | od -An -tx1 | tr -d ' \n' >"$TMP/token"

# PORT of the server whose log is $1, once it printed its line (10 s)
port_of() {
	i=0
	while [ $i -lt 100 ]; do
		p=$(sed -n 's/.*listening on http:\/\/127\.0\.0\.1:\([0-9]*\)\/.*/\1/p' "$1" 2>/dev/null | head -1)
		if [ -n "$p" ]; then
			echo "$p"
			return 0
		fi
		sleep 0.1
		i=$((i + 1))
	done
	return 1
}

# waits for /readyz 200 on port $1 (10 s)
ready() {
	i=0
	while [ $i -lt 100 ]; do
		[ "$(curl -s -o /dev/null -w '%{http_code}' "http://127.0.0.1:$1/readyz")" = 200 ] && return 0
		sleep 0.1
		i=$((i + 1))
	done
	return 1
}

# the PID of MPI rank $2 among mpirun $1's children
rank_pid() {
	for c in $(pgrep -P "$1"); do
		if tr '\0' '\n' <"/proc/$c/environ" 2>/dev/null | grep -qx "OMPI_COMM_WORLD_RANK=$2"; then
			echo "$c"
			return 0
		fi
	done
	return 1
}

# starts `mpirun -n $1 cuboidd --mpi [flags $2...]` (MPI_PID, MPI_PORT)
start_mpi() {
	n=$1
	shift
	mpirun --oversubscribe -n "$n" "$BUILD/cuboidd" --mpi --volumes "$VOLS" --port 0 --threads 1 \
		--quiet --web "$ROOT/web" --mpi-timeout-ms $TIMEOUT_MS --drain-ms $DRAIN_MS \
		--admin-token-file "$TMP/token" "$@" >"$TMP/mpi$n.out" 2>"$TMP/mpi$n.err" &
	set -- "$n"
	MPI_PID=$!
	PIDS="$PIDS $MPI_PID"
	JOB_PIDS=$MPI_PID
	if ! MPI_PORT=$(port_of "$TMP/mpi$1.out") || ! ready "$MPI_PORT"; then
		tail -20 "$TMP/mpi$1.err" >&2
		bad "mpirun -n $1: cuboidd --mpi did not become ready"
		return 1
	fi
	for r in $(seq 0 $(($1 - 1))); do
		p=$(rank_pid "$MPI_PID" "$r") || { bad "-n $1: no process of rank $r"; return 1; }
		PIDS="$PIDS $p"
		JOB_PIDS="$JOB_PIDS $p"
	done
}

# waits for the job started last to end, after killing what is left of it
# (a failed check must not hang the test)
end_job() {
	for p in $JOB_PIDS; do
		kill -CONT "$p" 2>/dev/null || true
		kill -9 "$p" 2>/dev/null || true
	done
	wait "$MPI_PID" 2>/dev/null || true
}

# job_gone WHAT T0 BOUND PID...: waits (15 s at most) for every PID to
# exit; fails unless they did within BOUND seconds of T0; then end_job
job_gone() {
	what=$1 t0=$2 bound=$3
	shift 3
	i=0
	while [ $i -lt 150 ]; do
		alive=0
		for p in "$@"; do
			kill -0 "$p" 2>/dev/null && alive=1
		done
		[ $alive = 0 ] && break
		sleep 0.1
		i=$((i + 1))
	done
	e=$(elapsed "$t0")
	if [ $alive = 1 ]; then
		bad "$what: the job still runs after $e s"
	elif within "$e" "$bound"; then
		echo "mpi-server.sh: $what: the job ended in $e s"
	else
		bad "$what: the job took $e s to end (bound $bound s)"
	fi
	end_job
}

# seconds since the epoch, with fractions
now() { date +%s.%N; }
elapsed() { awk -v a="$1" -v b="$(now)" 'BEGIN { printf "%.2f", b - a }'; }
within() { awk -v t="$1" -v m="$2" 'BEGIN { exit !(t <= m) }'; }

# the single process, the reference
"$BUILD/cuboidd" --volumes "$VOLS" --port 0 --threads 1 --quiet --web "$ROOT/web" \
	>"$TMP/one.out" 2>"$TMP/one.err" &
ONE_PID=$!
PIDS="$PIDS $ONE_PID"
ONE_PORT=$(port_of "$TMP/one.out") && ready "$ONE_PORT" || {
	bad "cuboidd did not start"
	exit 1
}

F="w=80&h=64"
cat >"$TMP/frames" <<EOF
volume=shells&$F
volume=shells&$F&az=30&el=20&interp=linear&algo=pixel
volume=shells&$F&az=200&el=-35&algo=tiled
volume=shells&$F&az=75&el=-15&interp=linear&algo=cuboid
volume=shells&$F&az=30&el=20&ortho=1&interp=linear
volume=shells&$F&az=90&el=0&ortho=1
volume=shells&$F&az=20&el=80&dist=0.3&interp=linear&algo=pixel
volume=shells&$F&az=250&el=-40&dist=0.3&interp=linear&algo=cuboid
volume=shells&$F&az=135&el=5&dist=0.3&algo=tiled
volume=shells&$F&az=30&el=20&blend=mip&interp=linear
volume=shells&$F&az=30&el=20&dist=0.3&blend=mip
volume=shells&$F&az=60&el=30&shade=1&interp=linear
volume=shells&$F&az=30&el=20&dist=0.3&shade=1&interp=linear
volume=shells&$F&az=30&el=20&blend=iso&iso=100&interp=linear
volume=shells&$F&az=200&el=-75&dist=0.3&blend=iso&iso=60&step=2.5
volume=shells&$F&az=45&el=10&tf=ct-bone&interp=linear
volume=ml&$F&az=30&el=20&interp=linear
volume=ml&$F&az=305&el=10&dist=0.3&shade=1&interp=linear
EOF
if [ $NVOLS = 3 ]; then
	echo "volume=ch2&$F&az=30&el=20&interp=linear&tf=ct-soft" >>"$TMP/frames"
	echo "volume=ch2&$F&az=200&el=-20&dist=0.4&shade=1&interp=linear" >>"$TMP/frames"
fi
NFRAMES=$(wc -l <"$TMP/frames")

# K ranks against the single process: frames, histograms, /stats
check_k() {
	k=$1
	start_mpi "$k" || return 0
	n=0
	while read -r q; do
		n=$((n + 1))
		a=$(curl -s -o "$TMP/a.png" -w '%{http_code}' "http://127.0.0.1:$MPI_PORT/render?$q")
		b=$(curl -s -o "$TMP/b.png" -w '%{http_code}' "http://127.0.0.1:$ONE_PORT/render?$q")
		if [ "$a" != 200 ] || [ "$b" != 200 ]; then
			bad "-n $k: $q: status $a (mpi) and $b (one process)"
		elif ! cmp -s "$TMP/a.png" "$TMP/b.png"; then
			bad "-n $k: $q: the PNG differs from one process's"
		fi
		checked=$((checked + 1))
	done <"$TMP/frames"
	for v in shells ml $([ $NVOLS = 3 ] && echo ch2); do
		curl -s "http://127.0.0.1:$MPI_PORT/volumes/$v/histogram" >"$TMP/ha"
		curl -s "http://127.0.0.1:$ONE_PORT/volumes/$v/histogram" >"$TMP/hb"
		grep -q '"bins":\[' "$TMP/ha" && cmp -s "$TMP/ha" "$TMP/hb" ||
			bad "-n $k: /volumes/$v/histogram differs from one process's"
	done
	# /stats: every rank took part in every frame; each holds its slab
	curl -s "http://127.0.0.1:$MPI_PORT/stats" >"$TMP/stats"
	curl -s "http://127.0.0.1:$ONE_PORT/volumes" | sed 's/{"name"/\n{"name"/g' |
		sed -n 's/^{"name":"\([^"]*\)".*"dims":\[[0-9]*,[0-9]*,\([0-9]*\)\].*"resident_bytes":\([0-9]*\),"brick".*/\1 \2 \3/p' \
			>"$TMP/whole"
	grep -o '"rank":[0-9]*,"frames":[0-9]*' "$TMP/stats" | sed 's/[^0-9]/ /g' >"$TMP/ranks"
	[ "$(wc -l <"$TMP/ranks")" = "$k" ] || bad "-n $k: /stats has $(wc -l <"$TMP/ranks") ranks"
	awk -v n="$NFRAMES" '$2 != n { exit 1 }' "$TMP/ranks" ||
		bad "-n $k: not every rank took part in all $NFRAMES frames: $(tr '\n' ' ' <"$TMP/ranks")"
	grep -o '"volume":"[^"]*","z0":[0-9]*,"z1":[0-9]*,"held":\[-*[0-9]*,-*[0-9]*\],"resident_bytes":[0-9]*' \
		"$TMP/stats" | sed 's/"volume":"\([^"]*\)","z0":\([0-9]*\),"z1":\([0-9]*\),"held":\[\(-*[0-9]*\),\(-*[0-9]*\)\],"resident_bytes":\([0-9]*\)/\1 \2 \3 \4 \5 \6/' \
		>"$TMP/slabs"
	slabs=$((slabs + $(wc -l <"$TMP/slabs")))
	[ "$(wc -l <"$TMP/slabs")" = $((NVOLS * k)) ] ||
		bad "-n $k: /stats lists $(wc -l <"$TMP/slabs") slabs, not $((NVOLS * k))"
	if ! awk -v k="$k" -v halo=$HALO 'NR == FNR { nz[$1] = $2; whole[$1] = $3; next }
		{
			name = $1; z0 = $2; z1 = $3; lo = $4; hi = $5; res = $6; n = nz[name]
			held = hi - lo
			most = int((n + k - 1) / k) + 2 * halo + 2
			if (!(name in nz) || held > most || res * (n + 2) > whole[name] * (held + 1) ||
			    res * (n + 2) < whole[name] * (z1 - z0)) {
				printf "FAIL: -n %d: %s slab %d..%d holds %d..%d, %d of %d bytes\n",
					k, name, z0, z1, lo, hi, res, whole[name] > "/dev/stderr"
				bad = 1
			}
			total[name] += z1 - z0
		}
		END { for (v in nz) if (total[v] != nz[v]) { print "FAIL: slabs do not cover " v > "/dev/stderr"; bad = 1 }
			exit bad }' "$TMP/whole" "$TMP/slabs"; then
		fail=$((fail + 1))
	fi
	curl -s "http://127.0.0.1:$MPI_PORT/metrics" >"$TMP/metrics"
	for r in $(seq 0 $((k - 1))); do
		for m in render_seconds_total wait_seconds_total sent_bytes_total resident_bytes; do
			grep -q "^cuboid_mpi_rank_$m{rank=\"$r\"} [0-9.]*$" "$TMP/metrics" ||
				bad "-n $k: /metrics lacks cuboid_mpi_rank_$m for rank $r"
		done
	done
}

check_k 2
# the halo bound, reloads, idle workers (on the 2-rank job)
code=$(curl -s -o "$TMP/body" -w '%{http_code}' "http://127.0.0.1:$MPI_PORT/render?$F&blend=iso&iso=80&step=5")
{ [ "$code" = 422 ] && grep -q -- "--mpi-halo 8" "$TMP/body"; } || bad "iso at step 5: $code $(cat "$TMP/body")"
code=$(curl -s -o "$TMP/body" -w '%{http_code}' -X POST -H "Authorization: Bearer $(cat "$TMP/token")" \
	"http://127.0.0.1:$MPI_PORT/admin/reload")
{ [ "$code" = 409 ] && grep -q "not available with --mpi" "$TMP/body"; } || bad "POST /admin/reload: $code $(cat "$TMP/body")"
R0=$(rank_pid "$MPI_PID" 0)
kill -HUP "$R0"
sleep 0.3
[ "$(curl -s -o /dev/null -w '%{http_code}' "http://127.0.0.1:$MPI_PORT/render?$F")" = 200 ] ||
	bad "no frame after SIGHUP"
W=$(rank_pid "$MPI_PID" 1)
t0=$(awk '{ print $14 + $15 }' "/proc/$W/stat")
sleep 2
t1=$(awk '{ print $14 + $15 }' "/proc/$W/stat")
# clock ticks (100 a second): under 20 % of a core over 2 s
[ $((t1 - t0)) -lt 40 ] || bad "an idle worker used $((t1 - t0)) ticks of CPU in 2 s"
kill -TERM "$R0"
t=$(now)
i=0
while kill -0 "$MPI_PID" 2>/dev/null && [ $i -lt 100 ]; do
	sleep 0.1
	i=$((i + 1))
done
if kill -0 "$MPI_PID" 2>/dev/null; then
	bad "mpirun -n 2 still runs 10 s after SIGTERM to rank 0"
	end_job
else
	wait "$MPI_PID" || bad "mpirun -n 2 exited $? after SIGTERM to rank 0 (a clean stop is 0)"
fi
echo "mpi-server.sh: -n 2: SIGTERM to rank 0 ended the job in $(elapsed "$t") s"

# a frame that is only slow: every rank stops at --deadline-ms (504), the
# job stays up, and the next frame is served as one process serves it
start_mpi 2 --deadline-ms 400 || exit 1
t=$(now)
code=$(curl -s -m 20 -o "$TMP/body" -w '%{http_code}' \
	"http://127.0.0.1:$MPI_PORT/render?volume=shells&w=1024&h=1024&step=0.05&interp=linear&shade=1")
e=$(elapsed "$t")
{ [ "$code" = 504 ] && grep -q "deadline" "$TMP/body"; } || bad "a slow frame: $code $(cat "$TMP/body")"
# the bound: well under --mpi-timeout-ms, which a slow frame must not reach
within "$e" 1.9 || bad "the slow frame's 504 took $e s (the timeout is $TIMEOUT_MS ms)"
code=$(curl -s -o "$TMP/body" -w '%{http_code}' "http://127.0.0.1:$MPI_PORT/readyz")
[ "$code" = 200 ] || bad "/readyz after a slow frame: $code $(cat "$TMP/body")"
q="volume=shells&$F&az=30&el=20&interp=linear"
a=$(curl -s -o "$TMP/a.png" -w '%{http_code}' "http://127.0.0.1:$MPI_PORT/render?$q")
curl -s -o "$TMP/b.png" "http://127.0.0.1:$ONE_PORT/render?$q"
{ [ "$a" = 200 ] && cmp -s "$TMP/a.png" "$TMP/b.png"; } || bad "the frame after a slow one: $a, or other bytes"
echo "mpi-server.sh: -n 2: a slow frame answered 504 in $e s; the job serves on"
kill -TERM "$(rank_pid "$MPI_PID" 0)"
job_gone "-n 2, SIGTERM after the slow frame" "$(now)" 8 "$MPI_PID"

check_k 3
# a hung worker: 503 naming it, /readyz 503, the job ends
W=$(rank_pid "$MPI_PID" 2)
kill -STOP "$W"
t=$(now)
code=$(curl -s -m 20 -o "$TMP/body" -w '%{http_code}' "http://127.0.0.1:$MPI_PORT/render?$F&az=10")
e=$(elapsed "$t")
# the bound: --mpi-timeout-ms + 1 s of pings, and slack for 2 busy cores
{ [ "$code" = 503 ] && grep -q "rank 2 did not answer" "$TMP/body"; } ||
	bad "a frame with rank 2 stopped: $code $(cat "$TMP/body")"
within "$e" 5 || bad "the 503 took $e s (bound: $TIMEOUT_MS ms + 1 s)"
code=$(curl -s -o "$TMP/body" -w '%{http_code}' "http://127.0.0.1:$MPI_PORT/readyz")
{ [ "$code" = 503 ] && grep -q "rank 2" "$TMP/body"; } || bad "/readyz with rank 2 stopped: $code"
code=$(curl -s -o /dev/null -w '%{http_code}' "http://127.0.0.1:$MPI_PORT/healthz")
[ "$code" = 200 ] || bad "/healthz with rank 2 stopped: $code"
code=$(curl -s -m 2 -o /dev/null -w '%{http_code}' "http://127.0.0.1:$MPI_PORT/render?$F&az=11")
[ "$code" = 503 ] || bad "a later frame with rank 2 stopped: $code (503 at once)"
# the bound: timeout + 1 s of pings + --drain-ms, and slack
job_gone "-n 3, rank 2 stopped" "$t" 8 "$MPI_PID"

# a worker that hangs while no frame is asked for: the heartbeat finds it
start_mpi 2 || exit 1
W=$(rank_pid "$MPI_PID" 1)
kill -STOP "$W"
t=$(now)
i=0
while [ "$(curl -s -m 1 -o "$TMP/body" -w '%{http_code}' "http://127.0.0.1:$MPI_PORT/readyz")" = 200 ] &&
	[ $i -lt 100 ]; do
	sleep 0.1
	i=$((i + 1))
done
e=$(elapsed "$t")
# the bound: the heartbeat's 1 s + --mpi-timeout-ms, and slack
if grep -q "rank 1 did not answer a heartbeat" "$TMP/body"; then
	within "$e" 5 || bad "/readyz took $e s to fail with rank 1 stopped (bound: 1 s + $TIMEOUT_MS ms)"
else
	bad "/readyz with rank 1 stopped and no frames: $(cat "$TMP/body")"
fi
job_gone "-n 2, rank 1 stopped between frames" "$t" 8 "$MPI_PID"

# a dead worker: mpirun ends the job, rank 0 with it
start_mpi 3 || exit 1
R0=$(rank_pid "$MPI_PID" 0)
W=$(rank_pid "$MPI_PID" 1)
kill -9 "$W"
t=$(now)
job_gone "-n 3, rank 1 killed" "$t" 8 "$MPI_PID" "$R0"

kill "$ONE_PID"
wait "$ONE_PID" 2>/dev/null || true
if [ "$fail" -ne 0 ]; then
	echo "mpi-server.sh: $fail checks failed" >&2
	exit 1
fi
echo "mpi-server.sh: $checked frames from 2 and 3 ranks byte-identical to one cuboidd; $slabs slabs within their bounds; per-rank /stats and /metrics; 422 past the halo, 409 reload; a stopped rank: 503 and the job ended, between frames too; a killed rank: the job ended"
