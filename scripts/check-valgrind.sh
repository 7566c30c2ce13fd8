#!/bin/sh
# Runs every cmocka test binary of BUILD under valgrind memcheck (the e2e
# scripts are not run here: tests/e2e/server-valgrind.sh is the request mix
# against cuboidd under memcheck, and `make valgrind` runs it after this).
#
#   scripts/check-valgrind.sh [BUILD] [TEST...]     (default build, all)
#
# VALGRIND_FLAGS overrides the memcheck flags (mk/check.mk passes
# --leak-check=full --error-exitcode=1 ...). Each test's valgrind log is
# BUILD/valgrind/<test>.log; a test fails on its own failure or on any
# memcheck error or leak. Test binaries that start cuboidd (test_server_*)
# run it natively: valgrind follows no child process.
# Prints one line per test with its wall time, then "N passed, N failed".
set -u
BUILD=${1:-build}
[ $# -gt 0 ] && shift
FLAGS=${VALGRIND_FLAGS:---leak-check=full --error-exitcode=1 --errors-for-leak-kinds=definite,indirect,possible --num-callers=30}
command -v valgrind >/dev/null || { echo "check-valgrind.sh: valgrind is not installed (scripts/deps.sh)" >&2; exit 1; }
mkdir -p "$BUILD/valgrind"
tests="$*"
[ -n "$tests" ] || tests=$(ls "$BUILD"/tests/ 2>/dev/null | grep '^test_' | grep -v '\.[do]$')
pass=0
fail=0
failed=""
for name in $tests; do
	t="$BUILD/tests/$(basename "$name")"
	[ -x "$t" ] || { echo "check-valgrind.sh: $t not built" >&2; fail=$((fail + 1)); continue; }
	log="$BUILD/valgrind/$(basename "$t").log"
	start=$(date +%s)
	# shellcheck disable=SC2086
	valgrind $FLAGS --log-file="$log" "$t" >"$log.out" 2>&1
	rc=$?
	secs=$(($(date +%s) - start))
	errs=$(sed -n 's/.*ERROR SUMMARY: \([0-9]*\) errors.*/\1/p' "$log" | tail -1)
	if [ "$rc" -eq 0 ]; then
		pass=$((pass + 1))
		echo "ok   $t (${secs} s, memcheck errors ${errs:-?})"
	else
		fail=$((fail + 1))
		failed="$failed $t"
		echo "FAIL $t (${secs} s, exit $rc, memcheck errors ${errs:-?}; $log)"
		grep -E '^==[0-9]+== +(Invalid|Conditional|Use of|Syscall|Mismatched|.*definitely|.*indirectly|.*possibly)' "$log" | head -10
		tail -5 "$log.out"
	fi
done
[ -n "$failed" ] && echo "failed:$failed"
echo "$pass passed, $fail failed"
[ "$fail" -eq 0 ]
