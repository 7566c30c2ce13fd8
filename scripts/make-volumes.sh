#!/bin/sh
# Makes the default volumes for `make run` in volumes/ (or $VOLUMES),
# skipping any that exist:
#   shells_256x256x256_uint8.raw  the nested-shells phantom (16 MiB),
#                                 written by build/cuboid-phantom
#   ch2.nii.gz                    a real MRI from Debian's mricron-data
#                                 (best effort: see fetch-mricron.sh)
# Phantoms of any size need no file: load "phantom:shells:N" or
# "phantom:ml:N" directly.
set -eu
cd "$(dirname "$0")/.."
BUILD=${BUILD:-build}
VOLUMES=${VOLUMES:-volumes}
mkdir -p "$VOLUMES"

shells="$VOLUMES/shells_256x256x256_uint8.raw"
if [ ! -s "$shells" ]; then
	if [ ! -x "$BUILD/cuboid-phantom" ]; then
		make --no-print-directory BUILD="$BUILD" "$BUILD/cuboid-phantom"
	fi
	"$BUILD/cuboid-phantom" shells 256 "$shells"
	echo "make-volumes: wrote $shells"
fi

scripts/fetch-mricron.sh "$VOLUMES/ch2.nii.gz"
