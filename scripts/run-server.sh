#!/bin/sh
# Starts cuboidd in the foreground on the volumes in volumes/ and the viewer
# in web/; it prints the URL to open ("cuboidd: listening on http://...").
# Ctrl-C (SIGINT) or SIGTERM stops it cleanly.
#
#   scripts/run-server.sh [BUILD] [cuboidd flags...]
#   environment: PORT (8080), LISTEN (127.0.0.1), VOLUMES (volumes), WEB (web)
#
# LISTEN=0.0.0.0 serves every network interface: a deliberate choice, since
# cuboidd has no authentication.
set -eu
BUILD=${1:-build}
[ $# -gt 0 ] && shift
ROOT=$(cd "$(dirname "$0")/.." && pwd)
cd "$ROOT"
BIN="$BUILD/cuboidd"
[ -x "$BIN" ] || { echo "run-server.sh: $BIN not built (run make)" >&2; exit 1; }
VOLUMES=${VOLUMES:-volumes}
[ -d "$VOLUMES" ] || { echo "run-server.sh: no $VOLUMES/ (run scripts/make-volumes.sh)" >&2; exit 1; }
echo "run-server.sh: serving $VOLUMES/ with the viewer from ${WEB:-web}/; Ctrl-C stops"
exec "$BIN" --listen "${LISTEN:-127.0.0.1}" --port "${PORT:-8080}" \
	--volumes "$VOLUMES" --web "${WEB:-web}" "$@"
