/*
 * cuboid-render-mpi - cuboid-render --mpi: one frame of one volume across
 * MPI ranks, byte for byte cuboid-render's image (docs/SCALING.md, "One
 * volume across MPI ranks").
 *
 *   mpirun -n K build/cuboid-render-mpi --volume SPEC [options] -o out.png
 *
 * Rank k holds slab k of z (cb_slab_bounds) and its halo only: a raw file
 * is read for those slices alone; other files and phantoms are loaded
 * whole, then cut (cb_volume_keep_slices). A frame is one or two sweeps
 * (cb_slab_directions): up, the ray states pass rank 0, 1, .., K-1; down,
 * K-1, .., 0; each rank renders its slab's part of every ray of the sweep
 * (cb_render_slab) between receiving the states and sending them on, band
 * of rows by band (--band), so that the ranks of a sweep work at once on
 * different bands. Rank 0 resolves the pixels and writes the PNG. Any
 * rank's error aborts the job (MPI_Abort).
 */
#include <mpi.h>

#include "cli.h"
#include "cuboid.h"
#include "cuboid_slab.h"
#include "cuboid_pool.h"

static const char USAGE[] =
    "usage: mpirun -n K cuboid-render-mpi --volume FILE|phantom:NAME:N "
    "[options] -o out.png\n"
    "  --mpi                   accepted (cuboid-render --mpi's spelling)\n"
    "  --volume SPEC           as cuboid-render; a raw file is read slab\n"
    "                          by slab, others whole, then cut\n"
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

/* What a rank measured over a frame. */
typedef struct rank_times {
	double render_ms, wait_ms; /* cb_render_slab; receiving */
	double sent_bytes;	   /* ray state sent */
	long long slab_rays;	   /* rays with samples in the slab */
} rank_times;

typedef struct job {
	int rank, size, nz, z0, z1;
	int band, bands; /* rows per band; bands per frame */
	const cb_volume *vol;
	const cb_render_params *p;
	const cb_parallel_for *pf;
	float *state;	    /* width * height * 4 */
	uint8_t *rgb;	    /* rank 0 */
	MPI_Request *reqs;  /* two per band */
	MPI_Request *freqs; /* the same for the final stream */
	/* sparse exchange (the default; NULL: --dense): per pixel whether
	 * the state leaving this rank's pass carries samples (cb_slab's
	 * carried_out), the states of those packed, and a received band's
	 * mask and states */
	uint8_t *carried, *rmask, *fmask;
	float *pack, *rpack, *fpack; /* f: the final stream's own, which
					the down sweep does not overwrite */
} job;

/* The message streams between two ranks (MPI tags, two each: the mask
 * and the states): a sweep's states, and an up sweep's last states sent
 * straight to rank 0. MPI keeps each stream's messages in order. */
enum { STREAM_SWEEP = 0, STREAM_FINAL = 2 };

static void die(const char *prog, int rank, const char *msg)
{
	fprintf(stderr, "%s: rank %d: %s\n", prog, rank, msg);
	MPI_Abort(MPI_COMM_WORLD, 1);
}

/* Band b's rows: [*row0, *row0 + *rows). */
static void band_rows(const job *j, int b, int *row0, int *rows)
{
	const int h = j->p->camera.height;
	*row0 = b * j->band;
	*rows = h - *row0 < j->band ? h - *row0 : j->band;
}

/* Band b's states: the frame's, from its first row on. */
static float *band_state(const job *j, int b, int *count)
{
	int row0, rows;
	band_rows(j, b, &row0, &rows);
	*count = rows * j->p->camera.width * 4;
	return j->state + (size_t)row0 * (size_t)j->p->camera.width * 4;
}

/* One pass of cb_render_slab over band b of this rank's slab. */
static void pass(const job *j, int b, int dir, int carried, int last,
		 rank_times *t)
{
	cb_slab s = {.z0 = j->z0, .z1 = j->z1, .direction = dir};
	band_rows(j, b, &s.row0, &s.rows);
	int count;
	s.state_out = band_state(j, b, &count);
	s.state_in = carried ? s.state_out : NULL;
	if (j->carried)
		s.carried_out =
		    j->carried + (size_t)s.row0 * j->p->camera.width;
	s.rgb = last ? j->rgb + (size_t)s.row0 * j->p->camera.width * 3 : NULL;
	cb_render_stats st;
	cb_error err;
	const double t0 = cli_now_ms();
	if (cb_render_slab(j->vol, j->p, j->pf, &s, &st, &err))
		die("cuboid-render-mpi", j->rank, err.message);
	t->render_ms += cli_now_ms() - t0;
	t->slab_rays += st.rays;
}

/* Band b's states from rank from: all of them (dense), or the mask and
 * the states it marks, unpacked into place (the others are not read). */
static void recv_band(const job *j, int b, int from, int stream, rank_times *t)
{
	int count;
	float *at = band_state(j, b, &count);
	const double t0 = cli_now_ms();
	if (!j->carried) {
		MPI_Recv(at, count, MPI_FLOAT, from, stream, MPI_COMM_WORLD,
			 MPI_STATUS_IGNORE);
		t->wait_ms += cli_now_ms() - t0;
		return;
	}
	const int pixels = count / 4;
	int got;
	MPI_Status st;
	MPI_Recv(j->rmask, pixels, MPI_BYTE, from, stream, MPI_COMM_WORLD,
		 MPI_STATUS_IGNORE);
	MPI_Recv(j->rpack, count, MPI_FLOAT, from, stream + 1, MPI_COMM_WORLD,
		 &st);
	MPI_Get_count(&st, MPI_FLOAT, &got);
	t->wait_ms += cli_now_ms() - t0;
	int n = 0;
	for (int i = 0; i < pixels && n + 4 <= got; i++)
		if (j->rmask[i]) {
			memcpy(at + (size_t)i * 4, j->rpack + n,
			       4 * sizeof *at);
			n += 4;
		}
}

/* Sends band b on without waiting (the rank goes on to the next band):
 * all its states, or the mask of the carried ones and those packed;
 * send_wait before its states change again. */
static void send_band(const job *j, int b, int to, int stream, rank_times *t)
{
	int count;
	float *at = band_state(j, b, &count);
	const int final = stream == STREAM_FINAL;
	MPI_Request *req = final ? &j->freqs[2 * b] : &j->reqs[2 * b];
	if (!j->carried) {
		MPI_Isend(at, count, MPI_FLOAT, to, stream, MPI_COMM_WORLD,
			  req);
		t->sent_bytes += (double)count * sizeof(float);
		return;
	}
	const int pixels = count / 4;
	const size_t first = (size_t)(at - j->state) / 4;
	uint8_t *mask = j->carried + first;
	float *pack = (final ? j->fpack : j->pack) + first * 4;
	if (final) {
		memcpy(j->fmask + first, mask, (size_t)pixels);
		mask = j->fmask + first;
	}
	int n = 0;
	for (int i = 0; i < pixels; i++)
		if (mask[i]) {
			memcpy(pack + n, at + (size_t)i * 4, 4 * sizeof *at);
			n += 4;
		}
	MPI_Isend(mask, pixels, MPI_BYTE, to, stream, MPI_COMM_WORLD, req);
	MPI_Isend(pack, n, MPI_FLOAT, to, stream + 1, MPI_COMM_WORLD, req + 1);
	t->sent_bytes += (double)pixels + (double)n * sizeof(float);
}

static void send_wait(const job *j, MPI_Request *reqs, rank_times *t)
{
	const double t0 = cli_now_ms();
	MPI_Waitall(2 * j->bands, reqs, MPI_STATUSES_IGNORE);
	t->wait_ms += cli_now_ms() - t0;
}

/*
 * One frame: the sweeps in order, band by band, so that rank r renders
 * band b while rank r + 1 (or r - 1) renders band b - 1 (a pipeline);
 * rank 0 ends with the pixels. The up sweep's last states go to rank 0
 * straight from rank K-1 (sparse), or with the down sweep (dense: every
 * state rides along).
 */
static void frame(const job *j, rank_times *t)
{
	const int dirs = cb_slab_directions(j->vol, j->p);
	const int r = j->rank, k = j->size, up_only = !(dirs & CB_SLAB_DOWN);
	/* the up sweep's last states straight to rank 0 */
	const int direct = k > 1 && (up_only || j->carried);
	int carried = 0;
	for (int b = 0; b < 2 * j->bands; b++)
		j->reqs[b] = j->freqs[b] = MPI_REQUEST_NULL;
	if (dirs & CB_SLAB_UP) {
		for (int b = 0; b < j->bands; b++) {
			if (r > 0)
				recv_band(j, b, r - 1, STREAM_SWEEP, t);
			pass(j, b, CB_SLAB_UP, r > 0, 0, t);
			if (r < k - 1)
				send_band(j, b, r + 1, STREAM_SWEEP, t);
			else if (direct)
				send_band(j, b, 0, STREAM_FINAL, t);
		}
		send_wait(j, j->reqs, t); /* the final stream waits below */
		carried = r == k - 1;
	}
	if (!up_only) {
		for (int b = 0; b < j->bands; b++) {
			if (r < k - 1)
				recv_band(j, b, r + 1, STREAM_SWEEP, t);
			if (r == 0 && direct && (dirs & CB_SLAB_UP))
				recv_band(j, b, k - 1, STREAM_FINAL, t);
			pass(j, b, CB_SLAB_DOWN, carried || r < k - 1, r == 0,
			     t);
			if (r > 0)
				send_band(j, b, r - 1, STREAM_SWEEP, t);
		}
		send_wait(j, j->reqs, t);
		send_wait(j, j->freqs, t);
		return;
	}
	send_wait(j, j->freqs, t);
	if (r != 0)
		return;
	/* rank 0 resolves the up sweep's states: an empty slab at the top
	 * (no samples) */
	job top = *j;
	top.z0 = top.z1 = j->nz;
	for (int b = 0; b < j->bands; b++) {
		if (k > 1)
			recv_band(j, b, k - 1, STREAM_FINAL, t);
		pass(&top, b, CB_SLAB_UP, 1, 1, t);
	}
}

/* Loads this rank's slab of spec (slices [lo, hi) once nz is known). */
static cb_volume *load_slab(const char *spec, cb_load_options *lo, int rank,
			    int size, int halo, int *z0, int *z1)
{
	cb_error err;
	cb_raw_name rn;
	cb_volume *v = NULL;
	if (cb_raw_name_parse(spec, &rn, &err) == CB_OK) {
		cb_slab_bounds(rn.dims[2], size, rank, z0, z1);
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
static int run_view(const job *j, const char *name, const char *png, int repeat)
{
	const int rank = j->rank, runs = repeat ? repeat + 1 : 1;
	const int kept = repeat ? repeat : 1;
	double times[3][64];
	rank_times t = {0};
	for (int r = 0; r < runs; r++) {
		MPI_Barrier(MPI_COMM_WORLD);
		rank_times one = {0};
		const double t0 = cli_now_ms();
		frame(j, &one);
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
	const char *volume = o.volume, *out = o.out;
	const int threads = o.threads, repeat = o.repeat;
	cb_load_options lo = o.lo;
	if (!volume)
		cli_bad(prog, "--volume", "", "is required");
	if (!out)
		cli_bad(prog, "-o", "", "is required");
	/* with --views, -o names each view's PNG: one %s, no other % */
	const char *pc = strchr(out, '%');
	if (views_file && (!pc || pc[1] != 's' || strchr(pc + 1, '%')))
		cli_bad(prog, "-o", out,
			"with --views: one %s, the view's name");
	cb_render_params p;
	cb_render_params_default(&p);
	cb_tf tf;
	cli_params_apply(prog, &cp, &p, &tf);
	cb_error err;

	job j = {.rank = rank, .size = size, .p = &p};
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
	j.band = band > 0 && band < p.camera.height ? band : p.camera.height;
	j.bands = (p.camera.height + j.band - 1) / j.band;
	j.state = malloc(pixels * 4 * sizeof *j.state);
	j.rgb = rank == 0 ? malloc(pixels * 3) : NULL;
	j.reqs = malloc((size_t)j.bands * 2 * sizeof *j.reqs);
	j.freqs = malloc((size_t)j.bands * 2 * sizeof *j.freqs);
	if (!dense) {
		j.carried = malloc(pixels);
		j.rmask = malloc(pixels);
		j.fmask = malloc(pixels);
		j.pack = malloc(pixels * 4 * sizeof *j.pack);
		j.rpack = malloc(pixels * 4 * sizeof *j.rpack);
		j.fpack = malloc(pixels * 4 * sizeof *j.fpack);
	}
	if (!j.state || (rank == 0 && !j.rgb) || !j.reqs || !j.freqs ||
	    (!dense && (!j.carried || !j.rmask || !j.fmask || !j.pack ||
			!j.rpack || !j.fpack)))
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
	free(j.fpack);
	free(j.rpack);
	free(j.pack);
	free(j.fmask);
	free(j.rmask);
	free(j.carried);
	free(j.freqs);
	free(j.reqs);
	free(j.rgb);
	free(j.state);
	cb_pool_destroy(pool);
	cb_volume_free(vol);
	MPI_Finalize();
	return rc;
}
