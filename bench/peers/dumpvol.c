/*
 * dumpvol.c - writes the 8-bit voxels that cuboid renders as a headerless
 * raw file, so that VTK and VolPack render exactly the same bytes.
 *
 * A NIfTI source is mapped to 8 bits by cuboid's loader (0.5-99.5
 * percentile window); dumping that result, rather than converting it a
 * second time elsewhere, is what makes the three renderers' inputs equal.
 *
 *   dumpvol SPEC OUTDIR NAME
 * writes OUTDIR/NAME_XxYxZ_uint8.raw (x fastest) and, if the spacing is
 * not 1,1,1, OUTDIR/NAME.json ({"spacing": [...]}, the raw loader's
 * sidecar), and prints "path X Y Z SX SY SZ" on stdout.
 */
#include "cuboid.h"

#include <stdio.h>
#include <stdlib.h>

int main(int argc, char **argv)
{
	if (argc != 4) {
		fprintf(stderr, "usage: dumpvol SPEC OUTDIR NAME\n");
		return 2;
	}
	cb_volume *v = NULL;
	cb_error err = {0};
	if (cb_volume_load(argv[1], NULL, &v, &err)) {
		fprintf(stderr, "dumpvol: %s\n", err.message);
		return 1;
	}
	char path[4096];
	snprintf(path, sizeof path, "%s/%s_%dx%dx%d_uint8.raw", argv[2], argv[3],
		 v->dims[0], v->dims[1], v->dims[2]);
	FILE *f = fopen(path, "wb");
	if (!f) {
		perror(path);
		cb_volume_free(v);
		return 1;
	}
	int ok = 1;
	for (int z = 0; z < v->dims[2] && ok; z++)
		for (int y = 0; y < v->dims[1] && ok; y++)
			ok = fwrite(cb_volume_row(v, y, z), 1, (size_t)v->dims[0],
				    f) == (size_t)v->dims[0];
	if (fclose(f) != 0 || !ok) {
		perror(path);
		cb_volume_free(v);
		return 1;
	}
	if (v->spacing[0] != 1 || v->spacing[1] != 1 || v->spacing[2] != 1) {
		char side[4096];
		snprintf(side, sizeof side, "%s/%s.json", argv[2], argv[3]);
		FILE *s = fopen(side, "w");
		if (!s || fprintf(s, "{\"spacing\": [%.17g, %.17g, %.17g]}\n",
				  v->spacing[0], v->spacing[1],
				  v->spacing[2]) < 0 ||
		    fclose(s) != 0) {
			perror(side);
			cb_volume_free(v);
			return 1;
		}
	}
	printf("%s %d %d %d %.17g %.17g %.17g\n", path, v->dims[0], v->dims[1],
	       v->dims[2], v->spacing[0], v->spacing[1], v->spacing[2]);
	cb_volume_free(v);
	return 0;
}
