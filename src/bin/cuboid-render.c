/*
 * cuboid-render - renders one frame of a volume to a PNG file.
 */
#include "cli.h"
#include "cuboid.h"
#include "cuboid_pool.h"

static const char USAGE[] =
    "usage: cuboid-render --volume FILE|phantom:NAME:N [options] -o out.png\n"
    "  --volume SPEC           raw (name_XxYxZ_type.raw), .nii, .nii.gz,\n"
    "                          .nrrd, .nhdr, or phantom:shells:N /\n"
    "                          phantom:ml:N\n"
    "  --threads N             threads rendering the frame (default: online\n"
    "                          cores)\n"
    "  --window LO:HI          source values mapped to 0..255 for non-uint8\n"
    "                          data (default: 0.5-99.5 percentile range)\n"
    "  --repeat K              render K times after a warm-up and print the\n"
    "                          median and minimum\n"
    "  -o FILE                 output PNG (also --output FILE)\n"
    "  --mpi                   see cuboid-render-mpi (one volume across MPI\n"
    "                          ranks, docs/SCALING.md)\n"
    "  -h                      this text (also --help)\n";

int main(int argc, char **argv)
{
	const char *prog = "cuboid-render";
	cli_render_opts o = {.threads = cli_online_cores()};
	cli_params cp = {0};
	cb_load_options_default(&o.lo);
	for (int i = 1; i < argc; i++) {
		const char *a = argv[i];
		if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
			fputs(USAGE, stdout);
			cli_params_help(stdout, NULL);
			fputs("Prints render_ms=<ms> (or render_ms_median=<ms> "
			      "render_ms_min=<ms>).\n",
			      stdout);
			return 0;
		} else if (!strcmp(a, "--mpi")) {
			cli_bad(prog, a, "",
				"is cuboid-render-mpi, run by mpirun -n K "
				"(built where mpicc is; docs/SCALING.md)");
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
	cb_error err;

	/* The pool first: the load's passes over the voxels use it too. */
	cb_pool *pool = cb_pool_create(threads - 1);
	if (!pool) {
		fprintf(stderr, "%s: cannot start %d threads\n", prog, threads);
		return 1;
	}
	cb_parallel_for pf = {cb_pool_parallel_for, pool};
	lo.parallel = &pf;
	cb_volume *vol = NULL;
	if (cb_volume_load(volume, &lo, &vol, &err)) {
		fprintf(stderr, "%s: %s\n", prog, err.message);
		cb_pool_destroy(pool);
		return 1;
	}
	if (cb_render_params_check(vol, &p, &err)) {
		fprintf(stderr, "%s: %s\n", prog, err.message);
		cb_volume_free(vol);
		cb_pool_destroy(pool);
		return 2;
	}
	size_t bytes = (size_t)p.camera.width * p.camera.height * 3;
	uint8_t *rgb = malloc(bytes);
	double *times = malloc(sizeof(double) * (size_t)(repeat ? repeat : 1));
	int rc = 1;
	if (!rgb || !times) {
		fprintf(stderr, "%s: out of memory for the image\n", prog);
		goto done;
	}
	int runs = repeat ? repeat + 1 : 1;
	for (int r = 0; r < runs; r++) {
		double t0 = cli_now_ms();
		if (cb_render(vol, &p, &pf, rgb, NULL, &err)) {
			fprintf(stderr, "%s: %s\n", prog, err.message);
			goto done;
		}
		double ms = cli_now_ms() - t0;
		if (!repeat)
			times[0] = ms;
		else if (r > 0)
			times[r - 1] = ms; /* r == 0 is the warm-up */
	}
	if (cb_png_write_file(out, rgb, p.camera.width, p.camera.height,
			      &err)) {
		fprintf(stderr, "%s: %s\n", prog, err.message);
		goto done;
	}
	if (!repeat) {
		printf("render_ms=%.3f\n", times[0]);
	} else {
		double mn = times[0];
		for (int r = 1; r < repeat; r++)
			mn = times[r] < mn ? times[r] : mn;
		printf("render_ms_median=%.3f render_ms_min=%.3f\n",
		       cli_median(times, repeat), mn);
	}
	rc = 0;
done:
	free(times);
	free(rgb);
	cb_pool_destroy(pool);
	cb_volume_free(vol);
	return rc;
}
