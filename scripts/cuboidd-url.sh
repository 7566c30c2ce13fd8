#!/bin/sh
# Waits for the one stdout line of a cuboidd started in the background,
# "cuboidd: listening on URL", and prints URL (without the trailing /).
#
#   URL=$(scripts/cuboidd-url.sh OUT PID [LOG])
#
# OUT is the file its stdout goes to, PID the process. Exits 1 when PID
# dies first (with LOG, its stderr, copied to stderr) or after 30 s. The
# scripts that start cuboidd (load and soak tests, cluster.sh) share it.
set -eu
OUT=$1
PID=$2
LOG=${3:-}
i=0
while [ $i -lt 300 ]; do
	URL=$(sed -n 's/^cuboidd: listening on \(http:[^ ]*\)$/\1/p' "$OUT" 2>/dev/null || true)
	[ -n "$URL" ] && { echo "${URL%/}"; exit 0; }
	if ! kill -0 "$PID" 2>/dev/null; then
		[ -n "$LOG" ] && cat "$LOG" >&2
		echo "cuboidd-url.sh: cuboidd (pid $PID) exited before listening" >&2
		exit 1
	fi
	sleep 0.1
	i=$((i + 1))
done
echo "cuboidd-url.sh: cuboidd (pid $PID) did not start in 30 s" >&2
exit 1
