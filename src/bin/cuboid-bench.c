/*
 * cuboid-bench - frame times of every traversal over a fixed sweep of
 * viewpoints. Not a test: a measurement, printed as JSON lines.
 *
 * For each view the algorithms run interleaved (warm-up of each, then K
 * rounds of one frame each), so a noisy neighbour slows them alike and the
 * ratios stay meaningful. ns per sample = median frame time / samples.
 */
#include "cli.h"
#include "cuboid.h"
#include "cuboid_pool.h"

static const char USAGE[] =
    "usage: cuboid-bench --volume FILE|phantom:NAME:N [--w W --h H]\n"
    "                    [--frames K] [--threads N] [options]\n"
    "  --volume SPEC           as cuboid-render's\n"
    "  --frames K              timed frames per (algorithm, view), K >= 1\n"
    "                          (default 5), after one warm-up frame each\n"
    "  --threads LIST          threads rendering a frame, or a comma list of\n"
    "                          up to 4 counts to run side by side,\n"
    "                          interleaved like --isa (default 1)\n"
    "  --algos LIST            comma list of pixel,tiled,cuboid (default\n"
    "                          all)\n"
    "  --views SET             all (26 axis/edge/corner directions + 6\n"
    "                          oblique), axis, oblique or quick (6 views)\n"
    "                          (default all)\n"
    "  --isa LIST              comma list of auto,scalar,avx2,avx512:\n"
    "                          sample loops to run side by side,\n"
    "                          interleaved (default auto; scalar with\n"
    "                          --paper)\n"
    "  --skip-list LIST        comma list of auto,on,off: skip settings to\n"
    "                          run side by side, interleaved like --isa\n"
    "  --budget-list LIST      comma list of up to 4 cuboid budgets to run\n"
    "                          side by side, interleaved like --isa\n"
    "  -h                      this text (also --help)\n";

/* The render parameters the sweep sets itself: the views set az and el,
 * --algos the traversal, --isa LIST the loop (this tool's own option of
 * the same name, a list). */
static const char *const SWEPT[] = {"az", "el", "algo", "isa", NULL};

typedef struct view {
	char name[16];
	double az, el;
} view;

/* The 26 directions from the centre toward the eye with components in
 * {-1, 0, 1}, then oblique ones. */
static int make_views(const char *set, view *out)
{
	int n = 0;
	int want_dirs = !strcmp(set, "all") || !strcmp(set, "axis");
	int want_obl = !strcmp(set, "all") || !strcmp(set, "oblique");
	if (want_dirs)
		for (int z = -1; z <= 1; z++)
			for (int y = -1; y <= 1; y++)
				for (int x = -1; x <= 1; x++) {
					int nz = (x != 0) + (y != 0) + (z != 0);
					if (nz == 0 ||
					    (!strcmp(set, "axis") && nz != 1))
						continue;
					view *v = &out[n++];
					snprintf(v->name, sizeof v->name,
						 "%c%c%c", "-0+"[x + 1],
						 "-0+"[y + 1], "-0+"[z + 1]);
					double len = sqrt((double)nz);
					v->el = asin(z / len) * 180 / M_PI;
					v->az = (x == 0 && y == 0)
						    ? 0
						    : atan2(x, -y) * 180 / M_PI;
				}
	static const double obl[6][2] = {{30, 20},   {75, -15}, {160, 40},
					 {250, -55}, {305, 10}, {12, 67}};
	if (want_obl)
		for (int i = 0; i < 6; i++) {
			view *v = &out[n++];
			snprintf(v->name, sizeof v->name, "obl%d", i + 1);
			v->az = obl[i][0];
			v->el = obl[i][1];
		}
	if (!strcmp(set, "quick")) {
		static const double q[6][2] = {
		    {0, 0}, {90, 0}, {0, 90}, {45, 35.26}, {30, 20}, {160, 40}};
		static const char *names[6] = {"0-0", "+00",  "00+",
					       "+-+", "obl1", "obl3"};
		for (int i = 0; i < 6; i++) {
			view *v = &out[n++];
			snprintf(v->name, sizeof v->name, "%s", names[i]);
			v->az = q[i][0];
			v->el = q[i][1];
		}
	}
	return n;
}

/* Cuboid order's per-view breakdown (the end of a JSON line): visits,
 * rays resumed, samples per resume, packets marched, cuboids not visited
 * for want of a live ray, and the vector lanes' use. */
static void print_breakdown(const cb_render_stats *st)
{
	if (st->cuboids || st->ray_resumes) {
		const double per =
		    st->ray_resumes
			? (double)(st->samples - st->samples_skipped) /
			      (double)st->ray_resumes
			: 0.0;
		printf(",\"visits\":%lld,\"resumes\":%lld,"
		       "\"samples_per_resume\":%.1f,\"packet_visits\":%lld,"
		       "\"cuboids_idle\":%lld",
		       st->cuboids, st->ray_resumes, per, st->packet_visits,
		       st->cuboids_idle);
		if (st->lane_steps)
			printf(",\"lane_use\":%.3f",
			       (double)st->lane_samples /
				   (double)st->lane_steps);
	}
	printf("}\n");
}

static const char *skip_name(int skip)
{
	return skip == CB_SKIP_AUTO ? "auto" : skip ? "on" : "off";
}

/* The summary object of one isa: best and worst ns per sample per
 * algorithm over the views, and their ratios. */
static void summary(const char *volume, const cb_volume *vol,
		    const cb_render_params *p, int threads, int frames,
		    int nviews, const int use[3], const char *isa,
		    const char *skip, double nsps[3][64])
{
	double best[3], worst[3];
	for (int al = 0; al < 3; al++) {
		best[al] = INFINITY;
		worst[al] = 0;
		for (int v = 0; v < nviews && use[al]; v++) {
			best[al] =
			    nsps[al][v] < best[al] ? nsps[al][v] : best[al];
			worst[al] =
			    nsps[al][v] > worst[al] ? nsps[al][v] : worst[al];
		}
	}
	printf("{\"summary\":true,\"volume\":\"%s\",\"dims\":[%d,%d,%d],"
	       "\"size\":[%d,%d],\"threads\":%d,\"interp\":\"%s\","
	       "\"frames\":%d,\"views\":%d,\"isa\":\"%s\",\"skip\":\"%s\","
	       "\"budget\":%d",
	       volume, vol->dims[0], vol->dims[1], vol->dims[2],
	       p->camera.width, p->camera.height, threads,
	       cb_interp_name(p->interp), frames, nviews, isa, skip,
	       p->cuboid_budget);
	for (int al = 0; al < 3; al++)
		if (use[al])
			printf(",\"best_%s_ns\":%.4f,\"worst_%s_ns\":%.4f",
			       cb_algo_name((cb_algo)al), best[al],
			       cb_algo_name((cb_algo)al), worst[al]);
	if (use[CB_ALGO_PIXEL]) {
		double bp = best[CB_ALGO_PIXEL];
		if (use[CB_ALGO_CUBOID])
			printf(",\"worst_cuboid_over_best_pixel\":%.3f,"
			       "\"best_cuboid_over_best_pixel\":%.3f",
			       worst[CB_ALGO_CUBOID] / bp,
			       best[CB_ALGO_CUBOID] / bp);
		printf(",\"worst_pixel_over_best_pixel\":%.3f",
		       worst[CB_ALGO_PIXEL] / bp);
		if (use[CB_ALGO_TILED])
			printf(",\"worst_tiled_over_best_pixel\":%.3f",
			       worst[CB_ALGO_TILED] / bp);
	}
	if (use[CB_ALGO_CUBOID] && use[CB_ALGO_TILED])
		printf(",\"worst_cuboid_over_worst_tiled\":%.3f",
		       worst[CB_ALGO_CUBOID] / worst[CB_ALGO_TILED]);
	printf("}\n");
}

int main(int argc, char **argv)
{
	const char *prog = "cuboid-bench";
	const char *volume = NULL, *views_set = "all";
	int frames = 5, threads[4] = {1}, nthr = 1;
	int use[3] = {1, 1, 1};
	cb_isa isas[4] = {CB_ISA_AUTO};
	int nisa = 1;
	/* skip settings to run side by side; none given: p.skip alone */
	int skips[3], nskip = 0;
	/* cuboid budgets to run side by side; none given: p's alone */
	int budgets[4], nbud = 0, budget_list = 0;
	int isa_list = 0;
	cli_params cp = {0};
	for (int i = 1; i < argc; i++) {
		const char *a = argv[i];
		if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
			fputs(USAGE, stdout);
			cli_params_help(stdout, SWEPT);
			fputs("Prints one JSON object per (algo, isa, skip, "
			      "threads, budget, view), then a\nsummary object "
			      "per (isa, skip, threads, budget). At most 48 "
			      "variants\n(isa x skip x threads x budget).\n",
			      stdout);
			return 0;
		} else if (!strcmp(a, "--volume")) {
			volume = cli_value(prog, argc, argv, &i);
		} else if (!strcmp(a, "--frames")) {
			frames = cli_int(
			    prog, a, cli_value(prog, argc, argv, &i), 1, 10000);
		} else if (!strcmp(a, "--threads")) {
			const char *v = cli_value(prog, argc, argv, &i);
			char item[4][CLI_ITEM];
			nthr = cli_list(prog, a, v, 4, item);
			for (int k = 0; k < nthr; k++)
				threads[k] = cli_int(prog, a, item[k], 1, 1024);
		} else if (!strcmp(a, "--algos")) {
			const char *v = cli_value(prog, argc, argv, &i);
			char item[3][CLI_ITEM];
			const int n = cli_list(prog, a, v, 3, item);
			use[0] = use[1] = use[2] = 0;
			for (int k = 0; k < n; k++) {
				cb_algo al;
				if (cb_algo_parse(item[k], &al))
					cli_bad(prog, a, v,
						"expected a list of "
						"pixel,tiled,cuboid");
				use[al] = 1;
			}
		} else if (!strcmp(a, "--isa")) {
			const char *v = cli_value(prog, argc, argv, &i);
			char item[4][CLI_ITEM];
			nisa = cli_list(prog, a, v, 4, item);
			isa_list = 1;
			for (int k = 0; k < nisa; k++) {
				if (cb_isa_parse(item[k], &isas[k]))
					cli_bad(prog, a, v,
						"expected a list of "
						"auto,scalar,avx2,avx512");
				if (!cb_isa_available(isas[k]))
					cli_bad(prog, a, v,
						"this CPU lacks one of them");
			}
		} else if (!strcmp(a, "--views")) {
			views_set = cli_value(prog, argc, argv, &i);
			if (strcmp(views_set, "all") &&
			    strcmp(views_set, "axis") &&
			    strcmp(views_set, "oblique") &&
			    strcmp(views_set, "quick"))
				cli_bad(prog, a, views_set,
					"expected all, axis, oblique or quick");
		} else if (!strcmp(a, "--budget-list")) {
			const char *v = cli_value(prog, argc, argv, &i);
			char item[4][CLI_ITEM];
			nbud = cli_list(prog, a, v, 4, item);
			budget_list = 1;
			for (int k = 0; k < nbud; k++)
				budgets[k] =
				    cli_int(prog, a, item[k], 0, 1 << 24);
		} else if (!strcmp(a, "--skip-list")) {
			const char *v = cli_value(prog, argc, argv, &i);
			char item[3][CLI_ITEM];
			nskip = cli_list(prog, a, v, 3, item);
			for (int k = 0; k < nskip; k++) {
				const char *t = item[k];
				if (!strcmp(t, "auto"))
					skips[k] = CB_SKIP_AUTO;
				else if (!strcmp(t, "on"))
					skips[k] = 1;
				else if (!strcmp(t, "off"))
					skips[k] = 0;
				else
					cli_bad(prog, a, v,
						"expected a list of "
						"auto,on,off");
			}
		} else if (cli_param(prog, argc, argv, &i, &cp)) {
			const char *name = cp.names[cp.n - 1];
			for (int k = 0; SWEPT[k]; k++)
				if (!strcmp(name, SWEPT[k]))
					cli_bad(prog, a, "",
						"is set by the sweep (--views, "
						"--algos, --isa LIST)");
		} else {
			cli_bad(prog, a, "", "unknown option");
		}
	}
	if (!volume)
		cli_bad(prog, "--volume", "", "is required");
	cb_render_params p;
	cb_render_params_default(&p);
	cb_tf tf;
	cli_params_apply(prog, &cp, &p, &tf);
	/* Nothing given: the parameter's value alone (the paper preset's
	 * scalar loop, or skip=off, or a cuboid_budget). */
	if (!isa_list)
		isas[0] = p.isa;
	if (nskip == 0)
		skips[nskip++] = p.skip;
	if (nbud == 0)
		budgets[nbud++] = p.cuboid_budget;
	/* Variants run side by side: every isa with every skip setting,
	 * thread count and cuboid budget; variant is = isa + nisa * (skip +
	 * nskip * (threads + nthr * budget)). */
	const int nvar = nisa * nskip * nthr * nbud;
	if (nvar > 48)
		cli_bad(
		    prog, "--budget-list", "",
		    "more than 48 variants (isa x skip x threads x budget)");
	cb_error err;
	cb_volume *vol = NULL;
	double t_load = cli_now_ms();
	if (cb_volume_load(volume, NULL, &vol, &err)) {
		fprintf(stderr, "%s: %s\n", prog, err.message);
		return 1;
	}
	t_load = cli_now_ms() - t_load;
	if (cb_render_params_check(vol, &p, &err)) {
		fprintf(stderr, "%s: %s\n", prog, err.message);
		cb_volume_free(vol);
		return 2;
	}
	/* every budget of the list by the library's own rule, before any
	 * frame; a fixed shape (--cuboid) would ignore them all */
	for (int k = 0; k < nbud && budget_list; k++) {
		if (p.cuboid[0] || p.cuboid[1] || p.cuboid[2])
			cli_bad(prog, "--budget-list", "",
				"has no effect with a fixed cuboid shape "
				"(--cuboid)");
		cb_render_params q = p;
		q.cuboid_budget = budgets[k];
		if (cb_render_params_check(vol, &q, &err))
			cli_bad(prog, "--budget-list", "", err.message);
	}
	cb_pool *pools[4] = {NULL, NULL, NULL, NULL};
	cb_parallel_for pfs[4];
	int pools_ok = 1;
	for (int k = 0; k < nthr; k++) {
		pools[k] = cb_pool_create(threads[k] - 1);
		pfs[k] = (cb_parallel_for){cb_pool_parallel_for, pools[k]};
		pools_ok &= pools[k] != NULL;
	}
	view views[64];
	int nviews = make_views(views_set, views);
	size_t bytes = (size_t)p.camera.width * p.camera.height * 3;
	uint8_t *rgb = malloc(bytes);
	double *t = malloc(sizeof(double) * (size_t)frames * 3 * 48);
	/* ns per sample of each (variant, algo, view), for the summary. */
	static double nsps[48][3][64];
	/* The loop each variant ran (auto resolved), per algorithm: volumes
	 * of 2 GiB or more take the vector loops in cuboid order only. */
	cb_isa ran[48][3];
	for (int is = 0; is < nvar; is++)
		for (int al = 0; al < 3; al++)
			ran[is][al] = isas[is % nisa];
	if (!pools_ok || !rgb || !t) {
		fprintf(stderr, "%s: out of memory or threads\n", prog);
		return 1;
	}
	fprintf(stderr, "%s: %s %dx%dx%d loaded in %.0f ms\n", prog, volume,
		vol->dims[0], vol->dims[1], vol->dims[2], t_load);
	for (int v = 0; v < nviews; v++) {
		p.camera.azimuth_deg = views[v].az;
		p.camera.elevation_deg = views[v].el;
		long long samples[3] = {0, 0, 0}, skipped[48][3];
		int skipping[48][3];
		cb_render_stats last[48][3];
		for (int round = -1; round < frames; round++)
			for (int al = 0; al < 3; al++)
				for (int is = 0; is < nvar && use[al]; is++) {
					p.algo = (cb_algo)al;
					p.isa = isas[is % nisa];
					p.skip = skips[is / nisa % nskip];
					p.cuboid_budget =
					    budgets[is / nisa / nskip / nthr];
					const int thr =
					    is / nisa / nskip % nthr;
					/* the warm-up frame counts lane use
					 * (a little slower, so untimed) */
					p.count_lanes = round < 0;
					cb_render_stats st;
					double t0 = cli_now_ms();
					if (cb_render(vol, &p, &pfs[thr], rgb,
						      &st, &err)) {
						fprintf(stderr, "%s: %s\n",
							prog, err.message);
						return 1;
					}
					double ms = cli_now_ms() - t0;
					samples[al] = st.samples;
					skipped[is][al] = st.samples_skipped;
					skipping[is][al] = st.skipping;
					if (round < 0)
						last[is][al] = st;
					ran[is][al] = st.isa;
					if (round >= 0)
						t[(al * 48 + is) * frames +
						  round] = ms;
				}
		for (int al = 0; al < 3; al++)
			for (int is = 0; is < nvar && use[al]; is++) {
				double *ts = &t[(al * 48 + is) * frames];
				double mn = ts[0];
				for (int k = 1; k < frames; k++)
					mn = ts[k] < mn ? ts[k] : mn;
				double med = cli_median(ts, frames);
				double ns =
				    samples[al] ? med * 1e6 / samples[al] : 0;
				nsps[is][al][v] = ns;
				printf("{\"algo\":\"%s\",\"isa\":\"%s\","
				       "\"view\":\"%s\",\"az\":%.2f,"
				       "\"el\":%.2f,\"median_ms\":%.3f,"
				       "\"min_ms\":%.3f,\"samples\":%lld,"
				       "\"skip\":\"%s\",\"skipping\":%d,"
				       "\"skipped\":%lld,\"threads\":%d,"
				       "\"budget\":%d,"
				       "\"ns_per_sample\":%.4f",
				       cb_algo_name((cb_algo)al),
				       cb_isa_name(ran[is][al]), views[v].name,
				       views[v].az, views[v].el, med, mn,
				       samples[al],
				       skip_name(skips[is / nisa % nskip]),
				       skipping[is][al], skipped[is][al],
				       threads[is / nisa / nskip % nthr],
				       budgets[is / nisa / nskip / nthr], ns);
				print_breakdown(&last[is][al]);
				fflush(stdout);
			}
	}
	for (int is = 0; is < nvar; is++) {
		p.cuboid_budget = budgets[is / nisa / nskip / nthr];
		summary(volume, vol, &p, threads[is / nisa / nskip % nthr],
			frames, nviews, use,
			cb_isa_name(ran[is][use[2]   ? 2
					    : use[1] ? 1
						     : 0]),
			skip_name(skips[is / nisa % nskip]), nsps[is]);
	}
	free(t);
	free(rgb);
	for (int k = 0; k < nthr; k++)
		cb_pool_destroy(pools[k]);
	cb_volume_free(vol);
	return 0;
}
