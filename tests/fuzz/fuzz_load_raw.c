/*
 * fuzz_load_raw.c - the raw loader (name_XxYxZ_type.raw + name.json).
 * The name is the only header a raw file has, so the input encodes it:
 *   byte 0..2  dims x, y, z = 1 + (byte % 24)
 *   byte 3     type = byte % 5 (uint8, int8, uint16, int16, float32);
 *              bit 7 set: the data is used as it is (its size may be wrong),
 *              clear: cut or zero-padded to exactly the size the name says
 *   byte 4     sidecar length L (0: no v.json)
 *   then       L bytes of v.json, then the voxel data.
 */
#include "fuzz_load.h"

static const char *const TYPES[5] = {"uint8", "int8", "uint16", "int16",
				     "float32"};
static const size_t ELEM[5] = {1, 1, 2, 2, 4};

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
	if (size < 5)
		return 0;
	int dims[3];
	for (int a = 0; a < 3; a++)
		dims[a] = 1 + data[a] % 24;
	const int t = (data[3] & 0x7f) % 5;
	const int as_is = data[3] >> 7;
	size_t side = data[4];
	const uint8_t *p = data + 5;
	size_t left = size - 5;
	side = side < left ? side : left;
	if (side > 0) {
		char jpath[512];
		fz_write("v.json", p, side, jpath, sizeof jpath);
	} else {
		fz_remove("v.json");
	}
	p += side;
	left -= side;

	char name[128], path[512];
	snprintf(name, sizeof name, "v_%dx%dx%d_%s.raw", dims[0], dims[1],
		 dims[2], TYPES[t]);
	size_t want = (size_t)dims[0] * dims[1] * dims[2] * ELEM[t];
	if (as_is || left == want) {
		fz_write(name, p, left, path, sizeof path);
	} else {
		uint8_t *buf = calloc(want, 1);
		if (!buf)
			abort();
		memcpy(buf, p, left < want ? left : want);
		fz_write(name, buf, want, path, sizeof path);
		free(buf);
	}
	fz_load_check(path, data[0] ^ data[1]);
	fz_remove(name);
	return 0;
}
