/*
 * cuboid-render-mpi - cuboid-render --mpi: one frame of one volume across
 * MPI ranks, byte for byte cuboid-render's image (docs/SCALING.md, "One
 * volume across MPI ranks").
 *
 *   mpirun -n K build/cuboid-render-mpi --volume SPEC [options] -o out.png
 *
 * Rank k holds slab k of z (cb_slab_bounds) and its halo only: a raw,
 * NIfTI or NRRD file, or a DICOM directory's series, is read for those
 * slices alone (cb_volume_probe, then cb_load_options.slices_set);
 * phantoms are made whole, then cut (cb_volume_keep_slices). A frame is the
 * band pipeline of src/mpi/slab_pipeline.h (shared with cuboidd --mpi): one or
 * two sweeps of the ray states through the ranks, band of rows by band
 * (--band). Rank 0 resolves the pixels and writes the PNG. Any rank's
 * error aborts the job (MPI_Abort).
 */
#include <mpi.h>

#include "cli.h"
#include "cuboid.h"
#include "cuboid_slab.h"
#include "cuboid_pool.h"
#include "mpi/slab_pipeline.h"

static const char USAGE[] =
    "usage: mpirun -n K cuboid-render-mpi --volume FILE|phantom:NAME:N "
    "[options] -o out.png\n"
    "  --mpi                   accepted (cuboid-render --mpi's spelling)\n"
    "  --volume SPEC           as cuboid-render; raw, NIfTI, NRRD and a\n"
    "                          DICOM directory are read slab by slab,\n"
    "                          phantoms made whole, then cut\n"
    "  --threads N             threads per rank (default 1)\n"
    "  --window LO:HI          as cuboid-render\n"
    "  --repeat R              render R times after a warm-up; times are\n"
    "                          medians (of the first 64)\n"
    "  --band ROWS             pipeline the ray states by bands of ROWS\n"
    "                          image rows (default 32; 0: the whole frame\n"
    "                          at once)\n"
    "  --dense                 send every ray's state, not only those that\n"
    "                          carry samples (with a mask)\n"
    "  --views FILE            one frame per line NAME AZ EL (the other\n"
    "                          parameters as given); -o then holds %s\n"
    "  -o FILE                 output PNG, written by rank 0\n";

static void die(const char *prog, int rank, const char *msg)
{
	fprintf(stderr, "%s: rank %d: %s\n", prog, rank, msg);
	MPI_Abort(MPI_COMM_WORLD, 1);
}

/* Loads this rank's slab of spec (slices [lo, hi) once nz is known). */
static cb_volume *load_slab(const char *spec, cb_load_options *lo, int rank,
			    int size, int halo, int *z0, int *z1)
{
	cb_error err;
	int dims[3];
	cb_volume *v = NULL;
	if (cb_volume_probe(spec, lo, dims, &err) == CB_OK) {
		cb_slab_bounds(dims[2], size, rank, z0, z1);
		lo->slices_set = 1;
		lo->slice_lo = *z0 - halo;
		lo->slice_hi = *z1 + halo;
		if (cb_volume_load(spec, lo, &v, &err))
			die("cuboid-render-mpi", rank, err.message);
		return v;
	}
	if (cb_volume_load(spec, lo, &v, &err))
		die("cuboid-render-mpi", rank, err.message);
	cb_slab_bounds(v->dims[2], size, rank, z0, z1);
	if (cb_volume_keep_slices(v, *z0 - halo, *z1 + halo, &err))
		die("cuboid-render-mpi", rank, err.message);
	return v;
}

/* This process's resident set (VmRSS, Linux), bytes; 0 if unknown. */
static long long rss_bytes(void)
{
	FILE *f = fopen("/proc/self/status", "r");
	char line[256];
	long long kb = 0;
	while (f && fgets(line, sizeof line, f))
		if (sscanf(line, "VmRSS: %lld kB", &kb) == 1)
			break;
	if (f)
		fclose(f);
	return kb * 1024;
}

static double median_of(double *v, int n)
{
	return n ? cli_median(v, n) : 0.0;
}

/* A view of --views: its name (in -o's %s) and camera angles. */
typedef struct view {
	char name[32];
	double az, el;
} view;

#define MAX_VIEWS 256

/* Reads --views FILE: lines "NAME AZ EL", '#' lines and blank ones
 * skipped. Returns the count, -1 on a bad file. */
static int read_views(const char *path, view *out)
{
	FILE *f = fopen(path, "r");
	if (!f)
		return -1;
	char line[256];
	int n = 0;
	while (fgets(line, sizeof line, f)) {
		view v;
		char extra;
		if (line[0] == '#' || line[strspn(line, " \t\r\n")] == '\0')
			continue;
		if (n == MAX_VIEWS || sscanf(line, "%31s %lf %lf %c", v.name,
					     &v.az, &v.el, &extra) != 3) {
			fclose(f);
			return -1;
		}
		out[n++] = v;
	}
	fclose(f);
	return n;
}

/* One view: a warm-up when repeating, then repeat frames (or one); rank
 * 0 writes the PNG and prints the frame's line, every rank its own. */
static int run_view(slabpipe_job *j, const char *name, const char *png,
		    int repeat)
{
	const int rank = j->rank, runs = repeat ? repeat + 1 : 1;
	const int kept = repeat ? repeat : 1;
	double times[3][64];
	slabpipe_times t = {0};
	for (int r = 0; r < runs; r++) {
		MPI_Barrier(MPI_COMM_WORLD);
		slabpipe_times one = {0};
		const double t0 = cli_now_ms();
		slabpipe_frame(j, &one);
		if (j->rc)
			die("cuboid-render-mpi", rank, j->err.message);
		double ms = cli_now_ms() - t0;
		/* the frame is done when rank 0 has it */
		MPI_Bcast(&ms, 1, MPI_DOUBLE, 0, MPI_COMM_WORLD);
		if (repeat && r == 0)
			continue; /* the warm-up */
		const int i = (repeat ? r - 1 : 0) % 64;
		times[0][i] = ms;
		times[1][i] = one.render_ms;
		times[2][i] = one.wait_ms;
		t.sent_bytes = one.sent_bytes;
		t.slab_rays = one.slab_rays;
	}
	const int n = kept < 64 ? kept : 64;
	const double frame_ms = median_of(times[0], n);
	t.render_ms = median_of(times[1], n);
	t.wait_ms = median_of(times[2], n);
	/* what this rank holds, beside the whole volume's storage */
	const cb_volume *vol = j->vol;
	const size_t resident = cb_volume_resident_bytes(vol);
	const int held = vol->slice_hi - vol->slice_lo;
	const size_t whole =
	    resident + vol->pitch_z * (size_t)(j->nz + 2 - held);
	for (int r = 0; r < j->size; r++) {
		MPI_Barrier(MPI_COMM_WORLD);
		if (r != rank)
			continue;
		printf("view=%s rank=%d slab=%d..%d held=%d..%d halo=%d "
		       "resident_bytes=%zu whole_bytes=%zu render_ms=%.3f "
		       "wait_ms=%.3f sent_bytes=%.0f slab_rays=%lld "
		       "rss_bytes=%lld\n",
		       name, rank, j->z0, j->z1, vol->slice_lo, vol->slice_hi,
		       cb_slab_halo(j->p), resident, whole, t.render_ms,
		       t.wait_ms, t.sent_bytes, t.slab_rays, rss_bytes());
		fflush(stdout);
	}
	double sent = t.sent_bytes, total_sent = 0;
	long long rays = t.slab_rays, total_rays = 0;
	MPI_Reduce(&sent, &total_sent, 1, MPI_DOUBLE, MPI_SUM, 0,
		   MPI_COMM_WORLD);
	MPI_Reduce(&rays, &total_rays, 1, MPI_LONG_LONG, MPI_SUM, 0,
		   MPI_COMM_WORLD);
	if (rank != 0)
		return 0;
	cb_error err;
	if (cb_png_write_file(png, j->rgb, j->p->camera.width,
			      j->p->camera.height, &err)) {
		fprintf(stderr, "cuboid-render-mpi: %s\n", err.message);
		return 1;
	}
	/* state_bytes: the whole frame's states, hop by hop; sparse_bytes:
	 * 16 bytes per ray per slab it has samples in, what sending only
	 * the rays that go on would take at most */
	const int dirs = cb_slab_directions(vol, j->p);
	printf("view=%s ranks=%d sweeps=%d frame_ms=%.3f state_bytes=%.0f "
	       "sparse_bytes=%lld pixels=%d\n",
	       name, j->size, !!(dirs & CB_SLAB_UP) + !!(dirs & CB_SLAB_DOWN),
	       frame_ms, total_sent, total_rays * 16,
	       j->p->camera.width * j->p->camera.height);
	fflush(stdout);
	return 0;
}

int main(int argc, char **argv)
{
	MPI_Init(&argc, &argv);
	int rank, size;
	MPI_Comm_rank(MPI_COMM_WORLD, &rank);
	MPI_Comm_size(MPI_COMM_WORLD, &size);
	const char *prog = "cuboid-render-mpi";
	const char *views_file = NULL;
	int band = 32, dense = 0;
	cli_render_opts o = {.threads = 1};
	cli_params cp = {0};
	cb_load_options_default(&o.lo);
	for (int i = 1; i < argc; i++) {
		const char *a = argv[i];
		if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
			if (rank == 0) {
				fputs(USAGE, stdout);
				cli_params_help(stdout, NULL);
			}
			MPI_Finalize();
			return 0;
		} else if (!strcmp(a, "--mpi")) {
			continue;
		} else if (!strcmp(a, "--dense")) {
			dense = 1;
		} else if (!strcmp(a, "--band")) {
			band = cli_int(prog, a, cli_value(prog, argc, argv, &i),
				       0, 16384);
		} else if (!strcmp(a, "--views")) {
			views_file = cli_value(prog, argc, argv, &i);
		} else if (!cli_render_opt(prog, argc, argv, &i, &o, &cp)) {
			cli_bad(prog, a, "", "unknown option");
		}
	}
	cb_render_params p;
	cb_tf tf;
	cli_render_finish(prog, &o, &cp, &p, &tf);
	const char *volume = o.volume, *out = o.out;
	const int threads = o.threads, repeat = o.repeat;
	cb_load_options lo = o.lo;
	/* with --views, -o names each view's PNG: one %s, no other % */
	const char *pc = strchr(out, '%');
	if (views_file && (!pc || pc[1] != 's' || strchr(pc + 1, '%')))
		cli_bad(prog, "-o", out,
			"with --views: one %s, the view's name");
	cb_error err;

	slabpipe_job j = {
	    .comm = MPI_COMM_WORLD, .rank = rank, .size = size, .p = &p};
	const int halo = cb_slab_halo(&p);
	cb_volume *vol = load_slab(volume, &lo, rank, size, halo, &j.z0, &j.z1);
	j.vol = vol;
	j.nz = vol->dims[2];
	/* the whole volume's value range (MIP's stop, cb_render_slab) */
	int range[2] = {-(int)vol->value_lo, (int)vol->value_hi};
	MPI_Allreduce(MPI_IN_PLACE, range, 2, MPI_INT, MPI_MAX, MPI_COMM_WORLD);
	vol->value_lo = (uint8_t)-range[0];
	vol->value_hi = (uint8_t)range[1];
	if (cb_render_params_check(vol, &p, &err))
		die(prog, rank, err.message);
	cb_pool *pool = cb_pool_create(threads - 1);
	if (!pool)
		die(prog, rank, "cannot start the threads");
	cb_parallel_for pf = {cb_pool_parallel_for, pool};
	j.pf = &pf;
	const size_t pixels = (size_t)p.camera.width * p.camera.height;
	j.rgb = rank == 0 ? malloc(pixels * 3) : NULL;
	if ((rank == 0 && !j.rgb) ||
	    slabpipe_size(&j, p.camera.width, p.camera.height, band, dense))
		die(prog, rank, "out of memory for the frame");
	int rc = 0;
	if (!views_file) {
		rc = run_view(&j, "-", out, repeat);
	} else {
		static view views[MAX_VIEWS];
		const int n = read_views(views_file, views);
		if (n < 0)
			die(prog, rank,
			    "--views: cannot read NAME AZ EL lines");
		for (int v = 0; v < n && !rc; v++) {
			char png[4096];
			if (snprintf(png, sizeof png, "%.*s%s%s",
				     (int)(pc - out), out, views[v].name,
				     pc + 2) >= (int)sizeof png)
				die(prog, rank,
				    "-o: the file name is too long");
			p.camera.azimuth_deg = views[v].az;
			p.camera.elevation_deg = views[v].el;
			rc = run_view(&j, views[v].name, png, repeat);
		}
	}
	slabpipe_free(&j);
	free(j.rgb);
	cb_pool_destroy(pool);
	cb_volume_free(vol);
	MPI_Finalize();
	return rc;
}
