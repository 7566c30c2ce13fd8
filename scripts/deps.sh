#!/bin/sh
# Installs the Debian packages cuboid needs, skipping those present.
# Runs as root on Debian 12 (as `make run` and `make test` do); elsewhere it
# only reports what is missing.
set -e
# openmpi-bin, libopenmpi-dev: build/cuboid-render-mpi and tests/e2e/mpi.sh
# (Open MPI: Debian's default MPI, docs/SCALING.md).
PKGS="build-essential pkg-config libmicrohttpd-dev libpng-dev zlib1g-dev libcjson-dev
libcmocka-dev libturbojpeg0-dev libniftiio-dev libnifti2-dev libteem-dev libgdcm-dev
libgdcm-tools wrk valgrind curl haproxy openssl openmpi-bin libopenmpi-dev"
missing=""
for p in $PKGS; do
	dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="$missing $p"
done
[ -z "$missing" ] && exit 0
if [ "$(id -u)" != 0 ]; then
	echo "deps: missing Debian packages:$missing (run as root, or apt-get install them)" >&2
	exit 1
fi
echo "deps: installing$missing"
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq --no-install-recommends $missing >/dev/null
