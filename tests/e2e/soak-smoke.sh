#!/bin/sh
# 20 s smoke run of the soak test (tests/load/soak.sh) inside `make test`:
# four 5-s segments at saturation with the full request mix. It checks what
# a short run can: no error answer, no socket error, a clean exit, and no
# gross growth (RSS under 10 %, p99 within 4x: 5-s segments on a shared
# machine are noisy). The real run is tests/load/soak.sh 600; its figures
# are in docs/RELIABILITY.md.
set -eu
cd "$(dirname "$0")/../.."
SEGMENT=5 RSS_MAX_PCT=10 P99_MAX_RATIO=4 exec tests/load/soak.sh 20
