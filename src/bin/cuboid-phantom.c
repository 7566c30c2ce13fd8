/*
 * cuboid-phantom - writes a phantom as an Open SciVis raw file, so the
 * default volumes for `make run` can be made without any download:
 *
 *   cuboid-phantom KIND N OUT.raw     (KIND shells or ml)
 *
 * OUT.raw should be named name_NxNxN_uint8.raw so the loader can read it
 * back; a name that parses as a raw name with other dimensions or type is
 * refused. The file is written beside OUT under a temporary name and
 * renamed, so an interrupted run never leaves a truncated volume behind.
 */
#include "cuboid.h"

#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

static int usage(void)
{
	fprintf(stderr, "usage: cuboid-phantom shells|ml N OUT.raw\n");
	return 2;
}

int main(int argc, char **argv)
{
	if (argc != 4)
		return usage();
	const char *kind = argv[1], *path = argv[3];
	char *end;
	long n = strtol(argv[2], &end, 10);
	if (*argv[2] == '\0' || *end != '\0' || n < 1 || n > CB_MAX_DIM)
		return usage();

	cb_error err = {0};
	cb_raw_name rn;
	if (cb_raw_name_parse(path, &rn, &err) == CB_OK &&
	    (rn.dims[0] != n || rn.dims[1] != n || rn.dims[2] != n ||
	     rn.type != CB_TYPE_UINT8)) {
		fprintf(stderr,
			"cuboid-phantom: %s does not name a %ldx%ldx%ld uint8 "
			"volume\n",
			path, n, n, n);
		return 1;
	}

	cb_volume *v;
	if (cb_phantom_create(kind, (int)n, NULL, &v, &err) != CB_OK) {
		fprintf(stderr, "cuboid-phantom: %s\n", err.message);
		return 1;
	}
	size_t tlen = strlen(path) + 32;
	char *tmp = malloc(tlen);
	if (!tmp) {
		cb_volume_free(v);
		fprintf(stderr, "cuboid-phantom: out of memory\n");
		return 1;
	}
	snprintf(tmp, tlen, "%s.tmp%ld", path, (long)getpid());
	FILE *f = fopen(tmp, "wb");
	int ok = f != NULL;
	for (int z = 0; ok && z < v->dims[2]; z++)
		for (int y = 0; ok && y < v->dims[1]; y++)
			ok =
			    fwrite(cb_volume_row(v, y, z), 1,
				   (size_t)v->dims[0], f) == (size_t)v->dims[0];
	if (f && fclose(f) != 0)
		ok = 0;
	if (ok && rename(tmp, path) != 0)
		ok = 0;
	if (!ok) {
		fprintf(stderr, "cuboid-phantom: cannot write %s: %s\n", path,
			strerror(errno));
		remove(tmp);
	}
	free(tmp);
	cb_volume_free(v);
	return ok ? 0 : 1;
}
