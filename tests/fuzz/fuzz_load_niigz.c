/*
 * fuzz_load_niigz.c - the NIfTI-1 loader on .nii.gz files, i.e. the strict
 * gzip reader (cb__read_data) behind a NIfTI header. Mutating compressed
 * bytes mostly breaks the CRC, so the harness compresses: the first input
 * byte picks a mode, the rest is the uncompressed file.
 *   mode % 4 == 0: one gzip member
 *   mode % 4 == 1: two members, split at byte (mode / 4) * 8 of the data
 *   mode % 4 == 2: one member with its last 1 + (mode / 4) % 16 bytes cut
 *                 (trailer or stream truncated)
 *   mode % 4 == 3: the rest written as it is (corrupt or plain data
 *                 under a .gz name)
 */
#include "fuzz_load.h"

#include <zlib.h>

/* Appends one gzip member of data[0..n) to buf at *len (cap bytes). */
static void gz_member(const uint8_t *data, size_t n, uint8_t *buf, size_t *len,
		      size_t cap)
{
	z_stream zs;
	memset(&zs, 0, sizeof zs);
	if (deflateInit2(&zs, 1, Z_DEFLATED, 15 + 16, 8, Z_DEFAULT_STRATEGY) !=
	    Z_OK)
		abort();
	zs.next_in = (Bytef *)data;
	zs.avail_in = (uInt)n;
	zs.next_out = buf + *len;
	zs.avail_out = (uInt)(cap - *len);
	if (deflate(&zs, Z_FINISH) != Z_STREAM_END)
		abort();
	*len = cap - zs.avail_out;
	deflateEnd(&zs);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
	if (size == 0)
		return 0;
	const unsigned mode = data[0];
	const uint8_t *d = data + 1;
	const size_t n = size - 1;
	char path[512];
	if (mode % 4 == 3) {
		fz_write("v.nii.gz", d, n, path, sizeof path);
	} else {
		size_t cap = 2 * (n + 64) + 1024, len = 0;
		uint8_t *buf = malloc(cap);
		if (!buf)
			abort();
		if (mode % 4 == 1) {
			size_t split = (size_t)(mode / 4) * 8;
			split = split < n ? split : n;
			gz_member(d, split, buf, &len, cap);
			gz_member(d + split, n - split, buf, &len, cap);
		} else {
			gz_member(d, n, buf, &len, cap);
		}
		if (mode % 4 == 2) {
			size_t cut = 1 + (mode / 4) % 16;
			len = cut < len ? len - cut : 0;
		}
		fz_write("v.nii.gz", buf, len, path, sizeof path);
		free(buf);
	}
	fz_load_check(path, n > 0 ? d[n - 1] : 0);
	return 0;
}
