#!/bin/sh
# 20 s smoke run of the soak test (tests/load/soak.sh) inside `make test`:
# four 5-s segments at saturation with the full request mix. It checks what
# a short run can: no error answer, no socket error, a clean exit, and no
# gross growth (RSS under 10 %, p99 within 4x: 5-s segments on a shared
# machine are noisy). The real run is tests/load/soak.sh 600; its figures
# are in docs/RELIABILITY.md.
set -eu
cd "$(dirname "$0")/../.."
RSS_MAX_PCT=10
P99_MAX_RATIO=4
case "${CUBOID_SANITIZER:-}" in
address)
	# ASan keeps freed blocks in a quarantine (256 MiB) and maps shadow
	# memory as it goes: RSS grows by design and says nothing of leaks,
	# which LeakSanitizer checks at exit instead.
	echo "soak-smoke.sh: RSS growth not checked under ASan (quarantine); LeakSanitizer checks leaks"
	RSS_MAX_PCT=100000 ;;
thread)
	# TSan frames take seconds: no p99 comparison, no RSS (shadow memory).
	RSS_MAX_PCT=100000
	P99_MAX_RATIO=1000 ;;
esac
SEGMENT=5 RSS_MAX_PCT=$RSS_MAX_PCT P99_MAX_RATIO=$P99_MAX_RATIO exec tests/load/soak.sh 20
