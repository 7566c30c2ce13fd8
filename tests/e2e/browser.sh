#!/bin/sh
# End-to-end browser test: starts a real cuboidd on an ephemeral port with
# small generated volumes (and a second one on one thread with a large
# volume, whose frames are slow: the viewer's adaptive quality), drives
# Debian's chromium with playwright-core (tests/e2e/browser.mjs) and saves
# screenshots to $BUILD/e2e/ (viewer.png, tf-editor.png).
#
# Installs what it needs: the chromium Debian package (as root) and
# playwright-core from npm into $BUILD/e2e (package-lock.json pins it).
# Never downloads a browser build of its own.
set -eu
# Under TSan a frame takes seconds and the page's waits (20 s) run out;
# the server's races are TSan's job in the test_server_* tests, the page's
# behaviour is checked by the plain and the ASan runs.
if [ "${CUBOID_SANITIZER:-}" = thread ]; then
	echo "browser.sh: skipped under TSan (frames too slow for the page's waits; the test_server_* tests cover the server under TSan)"
	exit 0
fi
BUILD=${BUILD:-build}
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
case "$BUILD" in /*) ;; *) BUILD="$ROOT/$BUILD" ;; esac
E2E="$BUILD/e2e"
CUBOIDD="$BUILD/cuboidd"

die() { echo "browser.sh: $*" >&2; exit 1; }
[ -x "$CUBOIDD" ] || die "$CUBOIDD not built (make first)"
missing=""
command -v node >/dev/null || missing="$missing nodejs"
command -v npm >/dev/null || missing="$missing npm"
[ -x /usr/bin/chromium ] || missing="$missing chromium"
if [ -n "$missing" ]; then
	[ "$(id -u)" = 0 ] || die "missing:$missing (apt-get install them)"
	echo "browser.sh: installing$missing"
	export DEBIAN_FRONTEND=noninteractive
	apt-get update -qq
	# shellcheck disable=SC2086
	apt-get install -y -qq --no-install-recommends $missing >/dev/null
fi

mkdir -p "$E2E"
cp "$ROOT/tests/e2e/package.json" "$ROOT/tests/e2e/package-lock.json" \
	"$ROOT/tests/e2e/browser.mjs" "$E2E/"
# npm ci only when the lock changed since the last install.
if ! cmp -s "$E2E/package-lock.json" "$E2E/node_modules/.cuboid-lock" 2>/dev/null; then
	(cd "$E2E" && timeout 300 npm ci --no-audit --no-fund --loglevel=error) ||
		die "npm ci failed"
	cp "$E2E/package-lock.json" "$E2E/node_modules/.cuboid-lock"
fi

TMP=$(mktemp -d /tmp/cuboid-e2e.XXXXXX)
PID=""
SLOW_PID=""
cleanup() {
	for p in $PID $SLOW_PID; do
		if kill -0 "$p" 2>/dev/null; then
			kill -TERM "$p" 2>/dev/null || true
			wait "$p" 2>/dev/null || true
		fi
	done
	rm -rf "$TMP"
}
trap cleanup EXIT INT TERM
# The volumes in a folder of their own: cuboidd loads every file of it, and
# the server's logs go next to it, not into it.
mkdir -p "$TMP/vols" "$TMP/slow"

# A 96^3 volume of nested shells and a solid core: enough structure to
# see the camera move.
node -e '
const n = 96, b = Buffer.alloc(n * n * n);
for (let z = 0; z < n; z++) for (let y = 0; y < n; y++) for (let x = 0; x < n; x++) {
  const dx = x - n / 2 + 0.5, dy = (y - n / 2 + 0.5) * 1.3, dz = z - n / 2 + 0.5;
  const r = Math.sqrt(dx * dx + dy * dy + dz * dz);
  let v = 0;
  if (r < 12) v = 230; else if (r > 20 && r < 24) v = 140; else if (r > 32 && r < 35 && x > n / 3) v = 90;
  b[x + n * (y + n * z)] = v;
}
require("fs").writeFileSync(process.argv[1], b);' "$TMP/vols/shells_96x96x96_uint8.raw"
# The slow server's 192^3 haze: values 30..70 everywhere, faint in the
# viewer's mri preset, so that no brick is skipped and few rays stop
# early: every frame samples the whole volume.
node -e '
const n = 192, b = Buffer.alloc(n * n * n);
for (let z = 0; z < n; z++) for (let y = 0; y < n; y++) for (let x = 0; x < n; x++) {
  b[x + n * (y + n * z)] = Math.round(50 + 20 * Math.sin(x / 6) * Math.sin(y / 8) * Math.sin(z / 10));
}
require("fs").writeFileSync(process.argv[1], b);' "$TMP/slow/haze_192x192x192_uint8.raw"
# A CT-like int16 volume in Hounsfield units: air (-1000) around a body of
# soft tissue (40) with a bone core (700): the viewer picks a CT preset
# for it from its negative values.
node -e '
const n = 48, b = Buffer.alloc(2 * n * n * n);
for (let z = 0; z < n; z++) for (let y = 0; y < n; y++) for (let x = 0; x < n; x++) {
  const r = Math.hypot(x - n / 2, (y - n / 2) * 1.4, (z - n / 2) * 0.8);
  b.writeInt16LE(r < 6 ? 700 : r < 18 ? 40 : -1000, 2 * (x + n * (y + n * z)));
}
require("fs").writeFileSync(process.argv[1], b);' "$TMP/vols/torso_48x48x48_int16.raw"

# Starts cuboidd on the volumes in $1 with the options after it; sets
# STARTED_PID and STARTED_URL (its log: $1.log).
start_server() {
	dir=$1
	shift
	: >"$dir.out" # before the server starts: the wait below reads it at once
	"$CUBOIDD" --port 0 --volumes "$dir" --web "$ROOT/web" "$@" \
		>"$dir.out" 2>"$dir.log" &
	STARTED_PID=$!
	STARTED_URL=""
	i=0
	while [ $i -lt 100 ]; do
		STARTED_URL=$(sed -n 's/^cuboidd: listening on \(http:[^ ]*\)$/\1/p' "$dir.out")
		[ -n "$STARTED_URL" ] && break
		kill -0 "$STARTED_PID" 2>/dev/null || { cat "$dir.log" >&2; die "cuboidd exited"; }
		sleep 0.1
		i=$((i + 1))
	done
	[ -n "$STARTED_URL" ] || die "cuboidd did not report its port"
}
# --max-pixels: the viewer's full-resolution download asks for that much
start_server "$TMP/vols" --threads 2 --max-pixels 1500000
PID=$STARTED_PID
URL=$STARTED_URL
start_server "$TMP/slow" --threads 1
SLOW_PID=$STARTED_PID
SLOW_URL=$STARTED_URL
echo "browser.sh: cuboidd at $URL, the slow one at $SLOW_URL"

rc=0
PROFILE_DIR="$TMP/profile" DOWNLOADS="$TMP/downloads" timeout 240 node "$E2E/browser.mjs" "$URL" \
	"$E2E/viewer.png" "$SLOW_URL" || rc=$?

for p in $PID $SLOW_PID; do
	kill -TERM "$p"
	src=0
	wait "$p" || src=$?
	if [ "$src" -ne 0 ]; then
		echo "browser.sh: cuboidd $p exited $src after SIGTERM" >&2
		rc=1
	fi
done
PID=""
SLOW_PID=
[ "$rc" -eq 0 ] || { echo "browser.sh: server log tail:" >&2; tail -15 "$TMP/vols.log" >&2; }
exit "$rc"
