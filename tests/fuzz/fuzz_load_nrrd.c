/*
 * fuzz_load_nrrd.c - the NRRD loader on an attached .nrrd file: the input
 * is the file. (A header may still name a detached data file; only the
 * files of fuzz_load_nhdr exist next to it, and anything else it names is
 * opened read-only: run with stdin from /dev/null, as check-fuzz.sh does.)
 */
#include "fuzz_load.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
	if (fz_nrrd_known_leak(data, size))
		return 0;
	char path[512];
	fz_write("v.nrrd", data, size, path, sizeof path);
	fz_load_check(path, size > 0 ? data[size - 1] : 0);
	return 0;
}
