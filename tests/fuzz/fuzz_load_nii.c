/*
 * fuzz_load_nii.c - the NIfTI-1 loader on a plain .nii file: the input is
 * the file.
 */
#include "fuzz_load.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
	char path[512];
	fz_write("v.nii", data, size, path, sizeof path);
	fz_load_check(path, size > 0 ? data[size - 1] : 0);
	return 0;
}
