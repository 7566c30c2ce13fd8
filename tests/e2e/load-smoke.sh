#!/bin/sh
# Smoke run of the load test (tests/load/run.sh) inside `make test`: a few
# seconds of wrk against a fresh cuboidd with varying viewpoints; fails on
# any non-2xx answer, socket error, or an unclean server exit. The real
# measurement is tests/load/run.sh DURATION CONNECTIONS (see docs/SERVER.md).
set -eu
cd "$(dirname "$0")/../.."
W=${W:-256} H=${H:-256} exec tests/load/run.sh 3 4
