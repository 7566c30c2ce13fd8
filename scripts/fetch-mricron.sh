#!/bin/sh
# Copies the ch2.nii.gz MRI template (Colin Holmes' brain, from Debian's
# mricron-data package) to $1 (a directory, or a file path).
# Best effort: without apt, network or the package it prints a warning and
# exits 0, so `make run` still works with the phantom volumes alone.
set -u
dest=${1:?usage: fetch-mricron.sh DEST}
case "$dest" in
*/) dest="${dest}ch2.nii.gz" ;;
*) [ -d "$dest" ] && dest="$dest/ch2.nii.gz" ;;
esac
# Absolute, because the work happens in a temporary directory.
case "$dest" in
/*) ;;
*) dest="$(pwd)/$dest" ;;
esac
if [ -s "$dest" ]; then
	exit 0
fi
warn() {
	echo "fetch-mricron: warning: $*; skipping ch2.nii.gz" >&2
	exit 0
}
command -v apt-get >/dev/null 2>&1 || warn "apt-get not available"
command -v dpkg >/dev/null 2>&1 || warn "dpkg not available"
tmp=$(mktemp -d) || warn "cannot make a temporary directory"
trap 'rm -rf "$tmp"' EXIT INT TERM
cd "$tmp" || warn "cannot enter $tmp"
if ! apt-get download mricron-data >/dev/null 2>&1; then
	# Stale or missing package lists are the usual cause; refresh once
	# if we may.
	if [ "$(id -u)" = 0 ]; then
		apt-get update -qq >/dev/null 2>&1 || true
	fi
	apt-get download mricron-data >/dev/null 2>&1 ||
		warn "apt-get download mricron-data failed"
fi
deb=$(ls ./mricron-data_*.deb 2>/dev/null | head -n 1)
[ -n "$deb" ] || warn "no mricron-data package downloaded"
dpkg -x "$deb" x || warn "cannot unpack $deb"
src=$(find x -name ch2.nii.gz -type f | head -n 1)
[ -n "$src" ] || warn "ch2.nii.gz not found in $deb"
mkdir -p "$(dirname "$dest")" || warn "cannot create $(dirname "$dest")"
# Copy then rename, so a failed copy never leaves half a file.
cp "$src" "$dest.tmp.$$" && mv "$dest.tmp.$$" "$dest" ||
	{ rm -f "$dest.tmp.$$"; warn "cannot write $dest"; }
echo "fetch-mricron: wrote $dest"
