#!/bin/sh
# Checks libcuboid's link-time surface against its headers, so that the
# naming rule of docs/DESIGN.md ("Layering") cannot silently break. Every
# global symbol the archive defines must
#   - start with cb_ (the library's one namespace: no other name leaks);
#   - if public (cb_x), be declared in include/*.h: a public name no user
#     can see is either an internal one misnamed or a missing declaration
#     (the failing allocator was one, a test tool in the library);
#   - if internal (cb__x), be declared in a src/*.h header and not in
#     include/: an internal name in the public headers leaks the layer
#     below, and one in no header should be static.
# Declarations are searched with comments removed, so a name only
# mentioned in a comment does not count. Weak C++ symbols of header code
# are not the library's own (see below).
#
#   scripts/check-symbols.sh [LIB]     (default build/libcuboid.a)
#
# Run by `make lint`. Prints each offending symbol; exits 1 if any.
set -u
LIB=${1:-build/libcuboid.a}
[ -f "$LIB" ] || { echo "check-symbols.sh: $LIB not built (make all)" >&2; exit 1; }
command -v nm >/dev/null || { echo "check-symbols.sh: nm not found (binutils)" >&2; exit 1; }

# The headers' text without /* */ and // comments.
uncommented() {
	awk '{
		line = $0; out = ""
		while (length(line)) {
			if (inc) {
				i = index(line, "*/")
				if (!i) { line = ""; break }
				line = substr(line, i + 2); inc = 0
			} else {
				i = index(line, "/*")
				if (!i) { out = out line; break }
				out = out substr(line, 1, i - 1) " "
				line = substr(line, i + 2); inc = 1
			}
		}
		sub(/\/\/.*/, "", out)
		print out
	}' "$@"
}
public=$(uncommented include/*.h)
internal=$(uncommented src/*.h)

# A declaration: the name as a whole word, then "(" (a function), "[",
# ";" or "=" (an object).
declares() {
	printf '%s\n' "$1" | grep -Eq "(^|[^A-Za-z0-9_])$2[[:space:]]*[][(;=]"
}

# Weak C++ symbols (nm W or V) that are mangled (_Z...) or unwinding
# references (DW.ref.*) are left out: the compiler emits them for the
# standard library's and GDCM's header code (template instantiations,
# inline functions) that src/load_dicom.cpp uses, and the linker merges
# them with every other copy. What that file defines itself is C (cb_) or
# in an anonymous namespace, and any strong symbol is still checked.
syms=$(nm -g --defined-only "$LIB" | awk 'NF == 3 && $2 ~ /^[A-Z]$/ &&
	!($2 ~ /^[WV]$/ && $3 ~ /^(_Z|DW\.ref\.)/) {print $3}' | sort -u)
[ -n "$syms" ] || { echo "check-symbols.sh: $LIB defines no global symbol" >&2; exit 1; }
bad=0
n=0
for s in $syms; do
	n=$((n + 1))
	case $s in
	cb__*)
		if declares "$public" "$s"; then
			echo "check-symbols.sh: internal $s is declared in include/"
			bad=$((bad + 1))
		elif ! declares "$internal" "$s"; then
			echo "check-symbols.sh: internal $s is declared in no src/*.h (make it static?)"
			bad=$((bad + 1))
		fi ;;
	cb_*)
		if ! declares "$public" "$s"; then
			echo "check-symbols.sh: public $s is not declared in include/ (internal: name it cb__)"
			bad=$((bad + 1))
		fi ;;
	*)
		echo "check-symbols.sh: $s is outside the cb_ namespace"
		bad=$((bad + 1)) ;;
	esac
done
if [ "$bad" -gt 0 ]; then
	echo "check-symbols.sh: $bad of $n global symbols of $LIB break the naming rule"
	exit 1
fi
echo "check-symbols.sh: $n global symbols of $LIB, all cb_ in include/ or cb__ in src/"
