#!/bin/sh
# mutate.sh - mutation testing: makes each small, plausible bug listed in
# tests/mutants.txt, one at a time, in a scratch copy of the repository,
# builds it and runs the tests the list names for it; every mutant must
# make one of them fail (be "killed"). A survivor is a bug the tests let
# through, and fails the run. docs/RELIABILITY.md ("Mutation testing")
# has the last table and what to do with a survivor.
#
#   scripts/mutate.sh [-f] [-c] [-l LIST] [NAME...]
#     -f        only the mutants marked "fast: yes" (make mutate-fast)
#     -c        only check the list: every snippet found exactly once in
#               the current source (make lint runs this)
#     -l LIST   another list (default tests/mutants.txt)
#     NAME...   only these mutants
#   MUTATE_JOBS (2): make -j in the scratch copy
#   MUTATE_TIMEOUT (300): seconds a test may run before it counts as failed
#   MUTATE_KEEP=1: keep the scratch directory (its path is printed)
#
# The scratch copy is the working tree's tracked and untracked, not
# ignored files (git ls-files), so uncommitted changes are tested too;
# it is built once (the baseline, whose tests must all pass, or every
# mutant would be "killed" by a test that fails anyway), then each mutant
# rebuilds only what depends on its file. Prints a table: mutant, file,
# the test that killed it (or SURVIVED), seconds.
set -u
ROOT=$(cd "$(dirname "$0")/.." && pwd)
LIST="$ROOT/tests/mutants.txt"
FAST=0
CHECK=0
while getopts fcl: opt; do
	case "$opt" in
	f) FAST=1 ;;
	c) CHECK=1 ;;
	l) LIST=$OPTARG ;;
	*) echo "usage: $0 [-f] [-c] [-l LIST] [NAME...]" >&2; exit 2 ;;
	esac
done
shift $((OPTIND - 1))
ONLY="$*"
JOBS=${MUTATE_JOBS:-2}
TIMEOUT=${MUTATE_TIMEOUT:-300}
# Run from make or not, the inner builds are ours: no jobserver, no level.
unset MAKEFLAGS MFLAGS MAKELEVEL CUBOIDD CUBOID_FUZZ_DIR

die() { echo "mutate.sh: $*" >&2; exit 1; }
[ -f "$LIST" ] || die "no list $LIST"
WORK=$(mktemp -d "${TMPDIR:-/tmp}/cuboid-mutate.XXXXXX") || die "mktemp"
if [ "${MUTATE_KEEP:-0}" = 1 ]; then
	echo "mutate.sh: scratch directory $WORK (kept)"
else
	trap 'rm -rf "$WORK"' EXIT INT TERM
fi
now() { date +%s.%N; }
since() { awk -v a="$1" -v b="$(now)" 'BEGIN { printf "%.1f", b - a }'; }

# ---- the list: blocks of "key: value" lines, blank lines between ------
# Keys: name, file, find, replace, tests (test binaries, killers first),
# fast (yes/no), why. A value is everything after ": ", taken literally.
awk -v dir="$WORK/list" '
	function bad(msg) { printf "%s:%d: %s\n", FILENAME, NR, msg > "/dev/stderr"; err = 1; exit 2 }
	BEGIN { n = 0; inblock = 0; split("name file find replace tests fast why", k, " "); for (i in k) known[k[i]] = 1 }
	/^#/ { next }
	/^[ \t]*$/ { inblock = 0; next }
	{
		i = index($0, ": ")
		if (!i) bad("not \"key: value\": " $0)
		key = substr($0, 1, i - 1); val = substr($0, i + 2)
		if (!(key in known)) bad("unknown key \"" key "\"")
		if (!inblock) { n++; inblock = 1; d = sprintf("%s/%03d", dir, n); system("mkdir -p \"" d "\"") }
		if (seen[n, key]++) bad("\"" key "\" twice in one mutant")
		f = d "/" key; printf "%s", val > f; close(f)
	}
	END { if (!err) print n > (dir "/count") }
' "$LIST" || die "cannot read $LIST"
COUNT=$(cat "$WORK/list/count")
field() { cat "$WORK/list/$1/$2" 2>/dev/null; }

# Writes src with the single occurrence of the text in file ff replaced by
# that of rf to out; exit 3: not found, 4: found more than once.
replace_once() {
	awk -v ff="$2" -v rf="$3" -v out="$4" '
		BEGIN {
			getline find < ff; close(ff)
			repl = ""; if ((getline repl < rf) < 0) repl = ""; close(rf)
		}
		{ s = s $0 "\n" }
		END {
			i = index(s, find)
			if (!i || find == "") exit 3
			if (index(substr(s, i + 1), find)) exit 4
			printf "%s%s%s", substr(s, 1, i - 1), repl, substr(s, i + length(find)) > out
		}' "$1"
}

# ---- check every mutant against the current source ------------------
errors=0
selected=""
names=""
for i in $(seq -f %03g 1 "$COUNT"); do
	name=$(field "$i" name)
	file=$(field "$i" file)
	tests=$(field "$i" tests)
	where="mutant ${name:-#$i}"
	for key in name file find replace tests; do
		[ -f "$WORK/list/$i/$key" ] || { echo "$where: no \"$key\"" >&2; errors=$((errors + 1)); continue 2; }
	done
	case " $names " in *" $name "*) echo "$where: name used twice" >&2; errors=$((errors + 1)) ;; esac
	names="$names $name"
	if [ "$(field "$i" find)" = "$(field "$i" replace)" ]; then
		echo "$where: replace is find" >&2; errors=$((errors + 1))
	fi
	if [ ! -f "$ROOT/$file" ]; then
		echo "$where: no file $file" >&2; errors=$((errors + 1)); continue
	fi
	replace_once "$ROOT/$file" "$WORK/list/$i/find" "$WORK/list/$i/replace" "$WORK/probe"
	case $? in
	0) ;;
	3) echo "$where: snippet not found in $file (did a change move it? update tests/mutants.txt): $(field "$i" find)" >&2; errors=$((errors + 1)) ;;
	4) echo "$where: snippet found more than once in $file: $(field "$i" find)" >&2; errors=$((errors + 1)) ;;
	*) echo "$where: cannot apply to $file" >&2; errors=$((errors + 1)) ;;
	esac
	for t in $tests; do
		[ -f "$ROOT/tests/$t.c" ] || { echo "$where: no test tests/$t.c" >&2; errors=$((errors + 1)); }
	done
	if [ -n "$ONLY" ]; then
		case " $ONLY " in *" $name "*) ;; *) continue ;; esac
	elif [ "$FAST" = 1 ] && [ "$(field "$i" fast)" != yes ]; then
		continue
	fi
	selected="$selected $i"
done
for n in $ONLY; do
	case " $names " in *" $n "*) ;; *) echo "mutate.sh: no mutant named $n" >&2; errors=$((errors + 1)) ;; esac
done
[ "$errors" -eq 0 ] || die "$errors error(s) in $LIST"
if [ "$CHECK" = 1 ]; then
	echo "mutate.sh: $COUNT mutants, every snippet found once"
	exit 0
fi
[ -n "$selected" ] || die "no mutant selected"

# ---- scratch copy and baseline ----------------------------------------
T0=$(now)
SCR="$WORK/src"
mkdir -p "$SCR"
if git -C "$ROOT" rev-parse --git-dir >/dev/null 2>&1; then
	(cd "$ROOT" && git ls-files -z --cached --others --exclude-standard |
		xargs -0 sh -c 'for f; do [ -f "$f" ] && printf "%s\0" "$f"; done' sh |
		tar --null -T - -cf -) | tar -xf - -C "$SCR" || die "cannot copy the tree"
else
	(cd "$ROOT" && tar --exclude='./build*' -cf - .) | tar -xf - -C "$SCR" || die "cannot copy the tree"
fi
# The test binaries every selected mutant names, and cuboidd for the
# server tests.
all_tests=""
for i in $selected; do
	for t in $(field "$i" tests); do
		case " $all_tests " in *" $t "*) ;; *) all_tests="$all_tests $t" ;; esac
	done
done
targets_of() {
	tg=""
	for t in $1; do
		tg="$tg build/tests/$t"
		case "$t" in test_server_* | test_fuzz_regress) tg="$tg build/cuboidd" ;; esac
	done
	echo "$tg"
}
build() { make -C "$SCR" -j"$JOBS" --no-print-directory BUILD=build $(targets_of "$1") >"$2" 2>&1; }
# Runs the tests $1 in order; prints the first that fails (nothing if
# none does).
first_failing() {
	for t in $1; do
		if ! (cd "$SCR" && BUILD="$SCR/build" timeout "$TIMEOUT" "build/tests/$t") >"$WORK/test-$t.log" 2>&1; then
			echo "$t"
			return
		fi
	done
}
echo "mutate.sh: building the baseline in $SCR"
build "$all_tests" "$WORK/baseline-build.log" || { tail -30 "$WORK/baseline-build.log" >&2; die "the baseline does not build"; }
failing=$(first_failing "$all_tests")
[ -z "$failing" ] || { tail -30 "$WORK/test-$failing.log" >&2; die "the baseline fails $failing: fix that first"; }
echo "mutate.sh: baseline built and passing ($all_tests) in $(since "$T0") s"

# ---- the mutants -------------------------------------------------------
printf '| mutant | file | killed by | s |\n|---|---|---|---|\n'
killed=0
survived=0
broken=0
run=0
for i in $selected; do
	name=$(field "$i" name)
	file=$(field "$i" file)
	tests=$(field "$i" tests)
	t1=$(now)
	cp "$SCR/$file" "$WORK/orig"
	replace_once "$WORK/orig" "$WORK/list/$i/find" "$WORK/list/$i/replace" "$SCR/$file" ||
		die "$name: cannot apply"
	if ! build "$tests" "$WORK/build-$name.log"; then
		result="DOES NOT BUILD (invalid mutant; see below)"
		broken=$((broken + 1))
		tail -15 "$WORK/build-$name.log" >&2
	else
		killer=$(first_failing "$tests")
		if [ -n "$killer" ]; then
			result=$killer
			killed=$((killed + 1))
		else
			result="SURVIVED"
			survived=$((survived + 1))
		fi
	fi
	# A fresh copy (new mtime): the next build recompiles the original.
	cp "$WORK/orig" "$SCR/$file"
	touch "$SCR/$file"
	run=$((run + 1))
	printf '| %s | %s | %s | %s |\n' "$name" "$file" "$result" "$(since "$t1")"
done
echo
echo "mutate.sh: $run mutants: $killed killed, $survived survived, $broken did not build; $(since "$T0") s in all"
[ "$survived" -eq 0 ] && [ "$broken" -eq 0 ]
