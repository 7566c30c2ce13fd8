/*
 * cuboid-render - renders one frame of a volume to a PNG file.
 */
#include "cli.h"
#include "cuboid.h"
#include "cuboid_pool.h"

static const char USAGE[] =
    "usage: cuboid-render --volume FILE|phantom:NAME:N --az DEG --el DEG\n"
    "                     [options] -o out.png\n"
    "  --volume SPEC    raw (name_XxYxZ_type.raw), .nii, .nii.gz, .nrrd,\n"
    "                   .nhdr, or phantom:shells:N / phantom:ml:N\n"
    "  --az DEG         azimuth about z (0: camera on -y; 90: on +x)\n"
    "  --el DEG         elevation toward +z (90: looking down)\n"
    "  --dist D         distance from the centre in bounding-sphere radii\n"
    "                   (default: the sphere just fills the shorter side;\n"
    "                   below 1 the camera may be inside the volume)\n"
    "  --fov DEG        perspective field of view across the shorter side\n"
    "                   (default 30)\n"
    "  --ortho          orthographic projection\n"
    "  --size WxH       image size (default 512x512)\n"
    "  --tf PRESET|SPEC transfer function: grey, ct-bone, ct-soft, mri, ...\n"
    "                   or V:R,G,B,A;V:R,G,B,A;... (default grey)\n"
    "  --algo A         pixel | tiled | cuboid (default cuboid)\n"
    "  --interp I       nearest | linear (default nearest)\n"
    "  --step D         sample distance in voxels (default 1; opacity is\n"
    "                   corrected)\n"
    "  --cuboid XxYxZ   fixed cuboid size (default: a shape chosen per\n"
    "                   frame, long along the view direction)\n"
    "  --tile N         tile side for --algo tiled (default 8)\n"
    "  --task-tile N    screen tile per thread task (default 64)\n"
    "  --cuboid-budget N voxels per cuboid when its shape follows the view\n"
    "                   (default 131072; 0: the paper's fixed 128x8x8)\n"
    "  --compositing C  front-to-back (default; early ray termination) or\n"
    "                   back-to-front (the paper's)\n"
    "  --termination A  front to back: stop a ray at opacity A (default\n"
    "                   0.99; 1 = never)\n"
    "  --skip           empty-space skipping on (the image is the same)\n"
    "  --no-skip        off (default: on per frame where it pays: 5 % or\n"
    "                   more of the bricks empty)\n"
    "  --paper          the published algorithm: back to front, no\n"
    "                   termination, 128x8x8 cuboids, scalar loop\n"
    "  --scalar         the paper's scalar loop, one ray at a time\n"
    "  --isa I          sample loop: auto (default), scalar, avx2 or avx512\n"
    "                   (the same image; one the CPU lacks is an error)\n"
    "  --threads N      threads rendering the frame (default: online\n"
    "                   cores)\n"
    "  --window LO:HI   source values mapped to 0..255 for non-uint8 data\n"
    "                   (default: 0.5-99.5 percentile range)\n"
    "  --repeat K       render K times after a warm-up and print the\n"
    "                   median and minimum\n"
    "  -o FILE          output PNG\n"
    "Prints render_ms=<ms> (or render_ms_median=<ms> render_ms_min=<ms>).\n";

int main(int argc, char **argv)
{
	const char *prog = "cuboid-render";
	const char *volume = NULL, *out = NULL, *tf_spec = "grey";
	int have_az = 0, have_el = 0, threads = cli_online_cores(), repeat = 0;
	cb_render_params p;
	cb_render_params_default(&p);
	int paper = 0, scalar = 0;
	cb_load_options lo;
	cb_load_options_default(&lo);
	for (int i = 1; i < argc; i++) {
		const char *a = argv[i];
		if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
			fputs(USAGE, stdout);
			return 0;
		} else if (!strcmp(a, "--volume")) {
			volume = cli_value(prog, argc, argv, &i);
		} else if (!strcmp(a, "--az")) {
			p.camera.azimuth_deg = cli_double(
			    prog, a, cli_value(prog, argc, argv, &i));
			have_az = 1;
		} else if (!strcmp(a, "--el")) {
			p.camera.elevation_deg = cli_double(
			    prog, a, cli_value(prog, argc, argv, &i));
			have_el = 1;
		} else if (!strcmp(a, "--dist")) {
			p.camera.distance = cli_double(
			    prog, a, cli_value(prog, argc, argv, &i));
		} else if (!strcmp(a, "--fov")) {
			p.camera.fov_deg = cli_double(
			    prog, a, cli_value(prog, argc, argv, &i));
		} else if (!strcmp(a, "--ortho")) {
			p.camera.orthographic = 1;
		} else if (!strcmp(a, "--size")) {
			int wh[2];
			cli_dims(prog, a, cli_value(prog, argc, argv, &i), 2,
				 wh);
			p.camera.width = wh[0];
			p.camera.height = wh[1];
		} else if (!strcmp(a, "--tf")) {
			tf_spec = cli_value(prog, argc, argv, &i);
		} else if (!strcmp(a, "--algo")) {
			const char *v = cli_value(prog, argc, argv, &i);
			if (cb_algo_parse(v, &p.algo))
				cli_bad(prog, a, v,
					"expected pixel, tiled or cuboid");
		} else if (!strcmp(a, "--interp")) {
			const char *v = cli_value(prog, argc, argv, &i);
			if (cb_interp_parse(v, &p.interp))
				cli_bad(prog, a, v,
					"expected nearest or linear");
		} else if (!strcmp(a, "--cuboid-budget")) {
			p.cuboid_budget =
			    cli_int(prog, a, cli_value(prog, argc, argv, &i), 0,
				    1 << 24);
		} else if (!strcmp(a, "--compositing")) {
			const char *v = cli_value(prog, argc, argv, &i);
			if (cb_compositing_parse(v, &p.compositing))
				cli_bad(
				    prog, a, v,
				    "expected front-to-back or back-to-front");
		} else if (!strcmp(a, "--termination")) {
			p.termination = cli_double(
			    prog, a, cli_value(prog, argc, argv, &i));
			if (!(p.termination > 0 && p.termination <= 1))
				cli_bad(prog, a, argv[i],
					"expected an opacity in (0, 1]");
		} else if (!strcmp(a, "--no-skip")) {
			p.skip = 0;
		} else if (!strcmp(a, "--skip")) {
			p.skip = 1;
		} else if (!strcmp(a, "--paper")) {
			paper = 1;
		} else if (!strcmp(a, "--scalar")) {
			scalar = 1;
		} else if (!strcmp(a, "--isa")) {
			const char *v = cli_value(prog, argc, argv, &i);
			if (cb_isa_parse(v, &p.isa))
				cli_bad(
				    prog, a, v,
				    "expected auto, scalar, avx2 or avx512");
		} else if (!strcmp(a, "--step")) {
			p.sample_distance = cli_double(
			    prog, a, cli_value(prog, argc, argv, &i));
		} else if (!strcmp(a, "--cuboid")) {
			cli_dims(prog, a, cli_value(prog, argc, argv, &i), 3,
				 p.cuboid);
		} else if (!strcmp(a, "--tile")) {
			p.tile = cli_int(
			    prog, a, cli_value(prog, argc, argv, &i), 1, 4096);
		} else if (!strcmp(a, "--task-tile")) {
			p.task_tile = cli_int(
			    prog, a, cli_value(prog, argc, argv, &i), 1, 4096);
		} else if (!strcmp(a, "--threads")) {
			threads = cli_int(
			    prog, a, cli_value(prog, argc, argv, &i), 1, 1024);
		} else if (!strcmp(a, "--window")) {
			const char *v = cli_value(prog, argc, argv, &i);
			char *end;
			lo.window_lo = strtod(v, &end);
			if (end == v || *end != ':')
				cli_bad(prog, a, v, "expected LO:HI");
			const char *h = end + 1;
			lo.window_hi = strtod(h, &end);
			if (end == h || *end || !isfinite(lo.window_lo) ||
			    !isfinite(lo.window_hi) ||
			    !(lo.window_lo < lo.window_hi))
				cli_bad(prog, a, v,
					"expected LO:HI with LO < HI");
			lo.window_set = 1;
		} else if (!strcmp(a, "--repeat")) {
			repeat =
			    cli_int(prog, a, cli_value(prog, argc, argv, &i), 1,
				    100000);
		} else if (!strcmp(a, "-o") || !strcmp(a, "--output")) {
			out = cli_value(prog, argc, argv, &i);
		} else {
			cli_bad(prog, a, "", "unknown option");
		}
	}
	if (!volume)
		cli_bad(prog, "--volume", "", "is required");
	if (!have_az)
		cli_bad(prog, "--az", "", "is required");
	if (!have_el)
		cli_bad(prog, "--el", "", "is required");
	if (!out)
		cli_bad(prog, "-o", "", "is required");
	if (paper)
		cb_render_params_paper(&p);
	if (scalar) /* wins over --isa, as the field it was did */
		p.isa = CB_ISA_SCALAR;
	cb_error err;
	cb_tf tf;
	if (cb_tf_parse(tf_spec, &tf, &err))
		cli_bad(prog, "--tf", tf_spec, err.message);
	p.tf = &tf;

	cb_volume *vol = NULL;
	if (cb_volume_load(volume, &lo, &vol, &err)) {
		fprintf(stderr, "%s: %s\n", prog, err.message);
		return 1;
	}
	if (cb_render_params_check(vol, &p, &err)) {
		fprintf(stderr, "%s: %s\n", prog, err.message);
		cb_volume_free(vol);
		return 2;
	}
	cb_pool *pool = cb_pool_create(threads - 1);
	if (!pool) {
		fprintf(stderr, "%s: cannot start %d threads\n", prog, threads);
		cb_volume_free(vol);
		return 1;
	}
	cb_parallel_for pf = {cb_pool_parallel_for, pool};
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
