/* blobs.c - the shared test volume (blobs.h). */
#include "blobs.h"

#include <math.h>

cb_volume *test_blobs_volume(int nx, int ny, int nz, const double *spacing,
			     unsigned seed)
{
	int dims[3] = {nx, ny, nz};
	cb_volume *v = NULL;
	cb_error err;
	if (cb_volume_create(&v, dims, spacing, 0, NULL, &err))
		return NULL;
	unsigned s = seed * 2654435761u + 1u;
	for (int z = 0; z < nz; z++)
		for (int y = 0; y < ny; y++) {
			uint8_t *row = cb_volume_row(v, y, z);
			for (int x = 0; x < nx; x++) {
				double u = (x + 0.5) / nx - 0.5,
				       w = (y + 0.5) / ny - 0.5,
				       t = (z + 0.5) / nz - 0.5;
				double r = sqrt(u * u + w * w + t * t);
				double val = 0;
				if (r < 0.45)
					val = 60 + 150 * fabs(sin(9 * r)) +
					      40 * sin(7 * u) * cos(5 * w);
				if (fabs(r - 0.3) < 0.03)
					val = 250;
				s ^= s << 13;
				s ^= s >> 17;
				s ^= s << 5;
				val += (double)(s % 21) - 10;
				row[x] = (uint8_t)(val < 0     ? 0
						   : val > 255 ? 255
							       : val);
			}
		}
	if (cb_volume_finish(v, &err)) {
		cb_volume_free(v);
		return NULL;
	}
	return v;
}
