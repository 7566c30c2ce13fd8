/*
 * fuzz_load_nhdr.c - the NRRD loader on a detached header (.nhdr) and its
 * data file. The input is the header, then the line "#DATA#", then the
 * data: written as d.raw and, gzip-compressed, as d.raw.gz, so a header can
 * name either ("data file: d.raw" with "encoding: raw", or d.raw.gz with
 * "encoding: gzip"). Without the marker there is no data file.
 */
#include "fuzz_load.h"

#include <zlib.h>

static const char MARK[] = "\n#DATA#\n";

static void write_gz(const uint8_t *data, size_t n)
{
	z_stream zs;
	memset(&zs, 0, sizeof zs);
	if (deflateInit2(&zs, 1, Z_DEFLATED, 15 + 16, 8, Z_DEFAULT_STRATEGY) !=
	    Z_OK)
		abort();
	size_t cap = deflateBound(&zs, (uLong)n);
	uint8_t *out = malloc(cap);
	if (!out)
		abort();
	zs.next_in = (Bytef *)data;
	zs.avail_in = (uInt)n;
	zs.next_out = out;
	zs.avail_out = (uInt)cap;
	if (deflate(&zs, Z_FINISH) != Z_STREAM_END)
		abort();
	char path[512];
	fz_write("d.raw.gz", out, cap - zs.avail_out, path, sizeof path);
	deflateEnd(&zs);
	free(out);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
	char path[512];
	const uint8_t *mark = memmem(data, size, MARK, sizeof MARK - 1);
	size_t hlen = mark ? (size_t)(mark - data) + 1 : size;
	if (mark) {
		const uint8_t *d = mark + sizeof MARK - 1;
		size_t dn = size - (size_t)(d - data);
		fz_write("d.raw", d, dn, path, sizeof path);
		write_gz(d, dn);
	} else {
		fz_remove("d.raw");
		fz_remove("d.raw.gz");
	}
	fz_write("v.nhdr", data, hlen, path, sizeof path);
	fz_load_check(path, hlen > 1 ? data[hlen - 2] : 0);
	return 0;
}
