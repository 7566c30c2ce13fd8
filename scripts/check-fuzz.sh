#!/bin/sh
# Runs the libFuzzer targets built by `make fuzz-build` (see mk/check.mk):
#
#   scripts/check-fuzz.sh FUZZ_BUILD SECONDS [TARGET...]
#
# Each target runs for SECONDS (-max_total_time) from its committed seeds in
# tests/fuzz/corpus/<target>/ plus a working corpus in
# FUZZ_BUILD/corpus/<target>/ (new inputs go there, never into git).
# A crash, leak, timeout or failed check is saved under
# FUZZ_BUILD/artifacts/<target>/ and fails the run; reproduce it with
#   FUZZ_BUILD/fuzz/<target> FILE
# and turn it into a regression test (tests/fuzz/README.md).
#
# Prints one line per target (execs, exec/s, cov, ft, corpus, crashes) and
# writes them to FUZZ_BUILD/fuzz-summary.txt; the full libFuzzer output is
# FUZZ_BUILD/logs/<target>.log. FUZZ_FLAGS adds libFuzzer flags (e.g.
# "-jobs=4 -workers=4" to use more cores per target).
set -u
BUILD=${1:?usage: check-fuzz.sh FUZZ_BUILD SECONDS [TARGET...]}
SECONDS_EACH=${2:-60}
shift 2 2>/dev/null || shift $#
ROOT=$(cd "$(dirname "$0")/.." && pwd)
cd "$ROOT" || exit 1

targets="$*"
if [ -z "$targets" ]; then
	for f in tests/fuzz/fuzz_*.c; do
		t=$(basename "$f" .c)
		targets="$targets $t"
	done
fi

# Per-target limits. max_len: inputs of the loaders are whole (small)
# files; a header lying about gigabytes must still fail within the 64 MiB
# budget of tests/fuzz/fuzz_load.h, hence the rss limit.
max_len() {
	case "$1" in
	fuzz_tf | fuzz_rawname) echo 1024 ;;
	fuzz_query) echo 9000 ;;
	*) echo 16384 ;;
	esac
}

summary="$BUILD/fuzz-summary.txt"
mkdir -p "$BUILD/logs"
: >"$summary"
fail=0
printf '%-18s %10s %8s %6s %6s %7s %s\n' target execs exec/s cov ft corpus result |
	tee -a "$summary"
for t in $targets; do
	bin="$BUILD/fuzz/$t"
	if [ ! -x "$bin" ]; then
		echo "check-fuzz: $bin not built (make fuzz-build)" >&2
		fail=1
		continue
	fi
	seeds="tests/fuzz/corpus/$t"
	work="$BUILD/corpus/$t"
	art="$BUILD/artifacts/$t"
	log="$BUILD/logs/$t.log"
	mkdir -p "$work" "$art" "$seeds"
	# stdin from /dev/null: a fuzzed NRRD header may name "-" or
	# /dev/stdin as its data file.
	# shellcheck disable=SC2086
	"$bin" -max_total_time="$SECONDS_EACH" -timeout=10 -rss_limit_mb=2560 \
		-max_len="$(max_len "$t")" -print_final_stats=1 \
		-artifact_prefix="$art/" ${FUZZ_FLAGS:-} "$work" "$seeds" \
		</dev/null >"$log" 2>&1
	rc=$?
	execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
	speed=$(sed -n 's/^stat::average_exec_per_sec: *//p' "$log" | tail -1)
	# The last status line: "#N DONE cov: C ft: F corp: K/..." (or the
	# last pulse/NEW line when the run was cut short).
	last=$(grep -E '^#[0-9]+' "$log" | tail -1)
	cov=$(echo "$last" | sed -n 's/.* cov: \([0-9]*\).*/\1/p')
	ft=$(echo "$last" | sed -n 's/.* ft: \([0-9]*\).*/\1/p')
	corp=$(echo "$last" | sed -n 's/.* corp: \([0-9]*\).*/\1/p')
	crashes=$(find "$art" -type f | wc -l)
	if [ "$rc" -eq 0 ] && [ "$crashes" -eq 0 ]; then
		result=ok
	else
		result="FAIL (rc $rc, $crashes artifact(s) in $art, log $log)"
		fail=1
	fi
	printf '%-18s %10s %8s %6s %6s %7s %s\n' "$t" "${execs:-?}" \
		"${speed:-?}" "${cov:-?}" "${ft:-?}" "${corp:-?}" "$result" |
		tee -a "$summary"
done
exit $fail
