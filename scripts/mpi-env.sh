# Sourced by the MPI tests (tests/e2e/mpi.sh, mpi-server.sh) with BUILD
# an absolute path, mpi_test the test's name and mpi_bin the binary it
# runs. Exits 0 (a skip, with a line saying why) where mpirun or
# $BUILD/$mpi_bin is missing and under TSan; otherwise sets what Open MPI
# needs here.
if ! command -v mpirun >/dev/null; then
	echo "$mpi_test: skipped: no mpirun (scripts/deps.sh installs Open MPI)"
	exit 0
fi
if [ ! -x "$BUILD/$mpi_bin" ]; then
	echo "$mpi_test: skipped: no $BUILD/$mpi_bin (built where mpicc is)"
	exit 0
fi
if [ "${CUBOID_SANITIZER:-}" = thread ]; then
	echo "$mpi_test: skipped under TSan (Open MPI's own threads are not instrumented)"
	exit 0
fi
# Open MPI's allocations outlive MPI_Finalize: not ours to report
export ASAN_OPTIONS="${ASAN_OPTIONS:+$ASAN_OPTIONS:}detect_leaks=0"
# as root (CI, containers) Open MPI wants both of these
if [ "$(id -u)" = 0 ]; then
	export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
fi
