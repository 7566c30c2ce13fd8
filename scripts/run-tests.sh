#!/bin/sh
# Runs every test: the cmocka binaries in BUILD/tests, then every executable
# tests/e2e/*.sh (server, browser and load tests; each starts what it needs).
# Prints one closing line "N passed, N failed"; exits non-zero on any failure.
BUILD=${1:-build}
pass=0
fail=0
failed=""
for t in "$BUILD"/tests/test_*; do
	[ -x "$t" ] || continue
	case "$t" in *.d | *.o) continue ;; esac
	echo "== $t"
	if "$t"; then pass=$((pass + 1)); else fail=$((fail + 1)); failed="$failed $t"; fi
done
for t in tests/e2e/*.sh; do
	[ -x "$t" ] || continue
	echo "== $t"
	if BUILD="$BUILD" "$t"; then pass=$((pass + 1)); else fail=$((fail + 1)); failed="$failed $t"; fi
done
[ -n "$failed" ] && echo "failed:$failed"
echo "$pass passed, $fail failed"
[ "$fail" -eq 0 ]
