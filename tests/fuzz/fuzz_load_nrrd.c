/*
 * fuzz_load_nrrd.c - the NRRD loader on an attached .nrrd file: the input
 * is the file. (A header may still name a detached data file; the loader
 * accepts only a regular file in the header's directory, finding F8.)
 */
#include "fuzz_load.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
	char path[512];
	fz_write("v.nrrd", data, size, path, sizeof path);
	fz_load_check(path, size > 0 ? data[size - 1] : 0);
	return 0;
}
