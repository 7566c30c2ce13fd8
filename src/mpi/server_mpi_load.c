/*
 * server_mpi_load.c - cuboidd --mpi's loads, on every rank (see
 * server_mpi.c's top): the same files in the same order, each rank its
 * slab and halo, the histograms summed over the ranks' own slices.
 */
#include "mpi/server_mpi_internal.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* ---- the loads, on every rank ------------------------------------------ */

/* See server_mpi_internal.h. */
void mpi_server__agree(mpi_server *m, int kind, int h, const char *what)
{
	int v[4] = {kind, -kind, h, -h};
	MPI_Allreduce(MPI_IN_PLACE, v, 4, MPI_INT, MPI_MAX, m->comm);
	if (v[0] == -v[1] && v[2] == -v[3])
		return;
	fprintf(stderr,
		"cuboidd: rank %d: the ranks list different volume files "
		"(at %s): every rank must see the same --volumes directory; "
		"ending the job\n",
		m->rank, what);
	MPI_Abort(m->comm, 2);
}

static int name_hash(const char *path, const char *series)
{
	const char *base = strrchr(path, '/');
	uint64_t h = catalog_hash(CATALOG_HASH_SEED, base ? base + 1 : path,
				  strlen(base ? base + 1 : path));
	h = catalog_hash(h, series, strlen(series));
	return (int)(h & 0x3fffffff) + 1;
}

/* Loads this rank's slab of path and its halo: a file or a directory of
 * one DICOM series with headers to probe (cb_volume_probe) as a slab, a
 * named series of a directory (no probe takes a series) whole and then
 * cut. Sets *z0, *z1. */
static int load_own(const mpi_server *m, const char *path, const char *series,
		    const char *name, const cb_load_options *lo_in,
		    cb_volume **out, int *z0, int *z1, cb_error *err)
{
	cb_load_options lo = *lo_in;
	int dims[3];
	cb_error ignored = {0};
	*out = NULL;
	if (!series[0] && cb_volume_probe(path, &lo, dims, &ignored) == CB_OK) {
		cb_slab_bounds(dims[2], m->size, m->rank, z0, z1);
		lo.slices_set = 1;
		lo.slice_lo = *z0 - m->halo;
		lo.slice_hi = *z1 + m->halo;
		return cb_volume_load(path, &lo, out, err);
	}
	int rc = series[0] ? cb_dicom_load(path, series, name, &lo, out, err)
			   : cb_volume_load(path, &lo, out, err);
	if (rc)
		return rc;
	cb_slab_bounds((*out)->dims[2], m->size, m->rank, z0, z1);
	rc = cb_volume_keep_slices(*out, *z0 - m->halo, *z1 + m->halo, err);
	if (rc) {
		cb_volume_free(*out);
		*out = NULL;
	}
	return rc;
}

/* Rank 0 keeps each rank's slab of the volume just loaded. */
static void keep_slabs(mpi_server *m, const char *name, const long long *info)
{
	pthread_mutex_lock(&m->stats_mu);
	if (m->nvols == m->cap_vols) {
		int cap = m->cap_vols ? 2 * m->cap_vols : 8;
		stats_mpi_slab *n = realloc(
		    m->slabs, (size_t)cap * (size_t)m->size * sizeof *n);
		if (!n) {
			pthread_mutex_unlock(&m->stats_mu);
			return; /* /stats then lacks it; the frames do not */
		}
		m->slabs = n;
		m->cap_vols = cap;
	}
	for (int r = 0; r < m->size; r++) {
		stats_mpi_slab *s = &m->slabs[m->nvols * m->size + r];
		const long long *k = info + 5 * r;
		snprintf(s->volume, sizeof s->volume, "%s", name);
		s->z0 = (int)k[0];
		s->z1 = (int)k[1];
		s->held_lo = (int)k[2];
		s->held_hi = (int)k[3];
		s->resident_bytes = k[4];
		m->ranks[r].resident_bytes += k[4];
	}
	m->nvols++;
	pthread_mutex_unlock(&m->stats_mu);
}

/* See server_mpi_internal.h. */
int mpi_server__slab_load(void *self, const char *path, const char *series,
			  const char *name, const cb_load_options *lo,
			  cb_volume **out, cb_error *err)
{
	mpi_server *m = self;
	mpi_server__agree(m, 1, name_hash(path, series), path);
	int z0 = 0, z1 = 0;
	cb_volume *v = NULL;
	int rc = load_own(m, path, series, name, lo, &v, &z0, &z1, err);
	/* the first rank that failed, and the dims (the same everywhere) */
	int d[7] = {rc ? -m->rank : -m->size};
	for (int i = 0; i < 3; i++) {
		d[1 + i] = v ? v->dims[i] : 0;
		d[4 + i] = v ? -v->dims[i] : 0;
	}
	MPI_Allreduce(MPI_IN_PLACE, d, 7, MPI_INT, MPI_MAX, m->comm);
	const int failed = -d[0];
	if (failed < m->size) {
		/* every rank fails it, with that rank's message */
		char msg[sizeof err->message];
		snprintf(msg, sizeof msg, "%s", err->message);
		MPI_Bcast(msg, (int)sizeof msg, MPI_CHAR, failed, m->comm);
		cb_volume_free(v);
		*out = NULL;
		int code = rc ? rc : CB_E_IO;
		MPI_Bcast(&code, 1, MPI_INT, failed, m->comm);
		return cb_error_set(err, code, "rank %d: %.200s", failed, msg);
	}
	if (d[1] != -d[4] || d[2] != -d[5] || d[3] != -d[6]) {
		cb_volume_free(v);
		*out = NULL;
		return cb_error_set(err, CB_E_INVALID,
				    "%s: the ranks read different dims", path);
	}
	/* the whole volume's histogram: each rank's own slices, added */
	uint64_t h[256];
	if (cb_volume_histogram_slices(v, z0, z1, h, NULL) != CB_OK) {
		/* load_own kept [z0, z1): a bug if not; every rank must
		 * take part in the sum, so the job ends rather than this
		 * load */
		fprintf(stderr,
			"cuboidd: rank %d: %s: slab %d..%d not held "
			"(slices %d..%d)\n",
			m->rank, path, z0, z1, v->slice_lo, v->slice_hi);
		MPI_Abort(m->comm, 2);
	}
	MPI_Allreduce(h, v->histogram, 256, MPI_UINT64_T, MPI_SUM, m->comm);
	v->value_lo = 255;
	v->value_hi = 0;
	for (int k = 0; k < 256; k++)
		if (v->histogram[k]) {
			if (k < v->value_lo)
				v->value_lo = (uint8_t)k;
			v->value_hi = (uint8_t)k;
		}
	long long mine[5] = {z0, z1, v->slice_lo, v->slice_hi,
			     (long long)cb_volume_resident_bytes(v)};
	long long *all =
	    m->rank == 0 ? calloc((size_t)m->size * 5, sizeof *all) : NULL;
	long long dummy[5];
	MPI_Gather(mine, 5, MPI_LONG_LONG, all ? all : dummy, 5, MPI_LONG_LONG,
		   0, m->comm);
	if (all)
		keep_slabs(m, name, all);
	free(all);
	*out = v;
	return CB_OK;
}
