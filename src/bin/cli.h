/*
 * cli.h - argument parsing shared by the command-line tools. Every bad
 * argument ends the program with one line naming it and exit status 2.
 */
#ifndef CUBOID_CLI_H
#define CUBOID_CLI_H

#include "cuboid.h"

#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

static inline void cli_bad(const char *prog, const char *opt, const char *value,
			   const char *why)
{
	fprintf(stderr, "%s: %s %s: %s (see --help)\n", prog, opt,
		value ? value : "", why);
	exit(2);
}

/* The value of option argv[*i] (advancing *i), or a usage error. */
static inline const char *cli_value(const char *prog, int argc, char **argv,
				    int *i)
{
	if (*i + 1 >= argc)
		cli_bad(prog, argv[*i], "", "needs a value");
	return argv[++*i];
}

static inline int cli_int(const char *prog, const char *opt, const char *s,
			  long lo, long hi)
{
	char *end;
	errno = 0;
	long v = strtol(s, &end, 10);
	if (end == s || *end || errno || v < lo || v > hi) {
		char why[96];
		snprintf(why, sizeof why, "not an integer in %ld..%ld", lo, hi);
		cli_bad(prog, opt, s, why);
	}
	return (int)v;
}

/* Longest item of a comma list (cli_list), with its terminator. */
#define CLI_ITEM 16

/* Splits the comma list s of option opt into 1..max items (each shorter
 * than CLI_ITEM) in out; returns how many, or a usage error. */
static inline int cli_list(const char *prog, const char *opt, const char *s,
			   int max, char out[][CLI_ITEM])
{
	int n = 0;
	const char *p = s;
	for (;;) {
		const size_t len = strcspn(p, ",");
		if (len == 0 || len >= CLI_ITEM || n == max) {
			char why[64];
			snprintf(why, sizeof why,
				 "expected 1 to %d comma-separated items", max);
			cli_bad(prog, opt, s, why);
		}
		memcpy(out[n], p, len);
		out[n++][len] = '\0';
		if (!p[len])
			return n;
		p += len + 1;
	}
}

/* ---- render parameters: the library's table (src/params.c) ---------- */

/* The render parameters of one command line, as name/value pairs in the
 * order given; cli_params_apply sets them all at once. */
#define CLI_MAX_PARAMS 64
typedef struct cli_params {
	int n;
	char names[CLI_MAX_PARAMS][32];
	const char *values[CLI_MAX_PARAMS];
} cli_params;

/*
 * If argv[*i] is a render parameter (--name V, --name=V, or --name alone
 * where the row has a bare value: --ortho, --skip, --paper, and the flag
 * aliases --scalar, --no-skip), records it in cp, advances *i past a
 * separate value and returns 1; returns 0 for anything else (a tool's own
 * option, or an unknown one). A row with a bare value takes the next
 * argument as its value only when that does not start with '-'.
 */
static inline int cli_param(const char *prog, int argc, char **argv, int *i,
			    cli_params *cp)
{
	const char *a = argv[*i];
	if (strncmp(a, "--", 2) != 0)
		return 0;
	const char *name = a + 2, *eq = strchr(name, '=');
	const size_t len = eq ? (size_t)(eq - name) : strlen(name);
	if (len == 0 || len >= sizeof cp->names[0])
		return 0;
	char key[sizeof cp->names[0]];
	memcpy(key, name, len);
	key[len] = '\0';
	const cb_param *row = cb_param_find(key);
	const cb_param_alias *al = row ? NULL : cb_param_alias_find(key);
	if (!row && !al)
		return 0;
	const char *bare = row ? row->bare : al->on ? "1" : NULL;
	const char *value;
	if (eq)
		value = eq + 1;
	else if (bare && (*i + 1 >= argc || argv[*i + 1][0] == '-'))
		value = bare;
	else
		value = cli_value(prog, argc, argv, i);
	if (cp->n == CLI_MAX_PARAMS)
		cli_bad(prog, a, "", "too many options");
	memcpy(cp->names[cp->n], key, len + 1);
	cp->values[cp->n++] = value;
	return 1;
}

/* Sets cp's pairs on p by the table's rules (tf: storage for a TF), or a
 * usage error naming the parameter. */
static inline void cli_params_apply(const char *prog, const cli_params *cp,
				    cb_render_params *p, cb_tf *tf)
{
	const char *names[CLI_MAX_PARAMS];
	for (int k = 0; k < cp->n; k++)
		names[k] = cp->names[k];
	cb_error err;
	if (cb_render_params_set_list(p, tf, cp->n, names, cp->values, &err)) {
		fprintf(stderr, "%s: %s (see --help)\n", prog, err.message);
		exit(2);
	}
}

/* One --help entry: "  --name ARG" padded to a column, then text wrapped
 * at words to 79 columns, continued in that column. */
static inline void cli_help_line(FILE *f, const char *opt, const char *text)
{
	enum { COLUMN = 26, WIDTH = 79 };
	int col = fprintf(f, "  %s", opt);
	const char *w = text;
	while (*w) {
		const size_t len = strcspn(w, " ");
		if (col >= COLUMN && col + 1 + (int)len > WIDTH) {
			fprintf(f, "\n");
			col = 0;
		}
		if (col < COLUMN)
			col += fprintf(f, "%*s", COLUMN - col, "");
		else
			col += fprintf(f, " ");
		col += fprintf(f, "%.*s", (int)len, w);
		w += len;
		while (*w == ' ')
			w++;
	}
	fprintf(f, "\n");
}

/* The --help lines of every row of the table but those named in skip
 * (NULL-terminated; rows a tool sweeps itself), then of the aliases:
 * the option, its help, its range and default. */
static inline void cli_params_help(FILE *f, const char *const *skip)
{
	fputs("Render parameters (the same names and values as GET "
	      "/render?name=value;\n--name=value works too):\n",
	      f);
	for (int i = 0; i < cb_param_count(); i++) {
		const cb_param *row = cb_param_at(i);
		int skipped = 0;
		for (int k = 0; skip && skip[k]; k++)
			skipped |= strcmp(skip[k], row->name) == 0;
		if (skipped)
			continue;
		char opt[64], range[400], text[600];
		snprintf(opt, sizeof opt, row->bare ? "--%s [%s]" : "--%s %s",
			 row->name, row->arg);
		cb_param_range(row, range, sizeof range);
		if (row->kind == CB_PARAM_PRESET) {
			/* "a=1&b=2" as "a=1, b=2": words to wrap at */
			int n = snprintf(text, sizeof text, "%s; 1 sets ",
					 row->help);
			for (const char *c = row->preset;
			     *c && n < (int)sizeof text - 3; c++)
				n += *c == '&' ? snprintf(text + n, 3, ", ")
					       : snprintf(text + n, 2, "%c", *c);
		} else
			snprintf(text, sizeof text, "%s (%s; default %s)",
				 row->help, range, row->def);
		cli_help_line(f, opt, text);
	}
	fputs("Older spellings, still accepted:\n", f);
	for (int i = 0; i < cb_param_alias_count(); i++) {
		const cb_param_alias *a = cb_param_alias_at(i);
		char opt[64], text[200];
		snprintf(opt, sizeof opt, a->arg ? "--%s %s" : "--%s", a->name,
			 a->arg ? a->arg : "");
		cb_param_alias_describe(a, text, sizeof text);
		cli_help_line(f, opt, text);
	}
}

/* --window LO:HI into lo (LO < HI, both finite). */
static inline void cli_window(const char *prog, const char *opt,
			      const char *v, cb_load_options *lo)
{
	char *end;
	lo->window_lo = strtod(v, &end);
	if (end == v || *end != ':')
		cli_bad(prog, opt, v, "expected LO:HI");
	const char *h = end + 1;
	lo->window_hi = strtod(h, &end);
	if (end == h || *end || !isfinite(lo->window_lo) ||
	    !isfinite(lo->window_hi) || !(lo->window_lo < lo->window_hi))
		cli_bad(prog, opt, v, "expected LO:HI with LO < HI");
	lo->window_set = 1;
}

/* The options cuboid-render and cuboid-render-mpi share. */
typedef struct cli_render_opts {
	const char *volume, *out;
	int threads, repeat;
	cb_load_options lo;
} cli_render_opts;

/* Takes argv[*i] (and its value) if it is --volume, --threads, --window,
 * --repeat or -o / --output, or a render parameter into cp; returns 0 for
 * any other argument. */
static inline int cli_render_opt(const char *prog, int argc, char **argv,
				 int *i, cli_render_opts *o, cli_params *cp)
{
	const char *a = argv[*i];
	if (!strcmp(a, "--volume"))
		o->volume = cli_value(prog, argc, argv, i);
	else if (!strcmp(a, "--threads"))
		o->threads =
		    cli_int(prog, a, cli_value(prog, argc, argv, i), 1, 1024);
	else if (!strcmp(a, "--window"))
		cli_window(prog, a, cli_value(prog, argc, argv, i), &o->lo);
	else if (!strcmp(a, "--repeat"))
		o->repeat = cli_int(prog, a, cli_value(prog, argc, argv, i), 1,
				    100000);
	else if (!strcmp(a, "-o") || !strcmp(a, "--output"))
		o->out = cli_value(prog, argc, argv, i);
	else
		return cli_param(prog, argc, argv, i, cp);
	return 1;
}

/* What cuboid-render and cuboid-render-mpi check once their command line
 * is read, written once: --volume and -o given, else a usage error; then
 * p is the defaults with cp's render parameters set (tf: storage for a
 * TF), or a usage error naming the bad one. */
static inline void cli_render_finish(const char *prog,
				     const cli_render_opts *o,
				     const cli_params *cp, cb_render_params *p,
				     cb_tf *tf)
{
	if (!o->volume)
		cli_bad(prog, "--volume", "", "is required");
	if (!o->out)
		cli_bad(prog, "-o", "", "is required");
	cb_render_params_default(p);
	cli_params_apply(prog, cp, p, tf);
}

static inline double cli_now_ms(void)
{
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return ts.tv_sec * 1e3 + ts.tv_nsec / 1e6;
}

static inline int cli_cmp_double(const void *a, const void *b)
{
	double x = *(const double *)a, y = *(const double *)b;
	return x < y ? -1 : x > y;
}

/* Median of v[0..n-1] (sorts v). */
static inline double cli_median(double *v, int n)
{
	qsort(v, (size_t)n, sizeof *v, cli_cmp_double);
	return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

static inline int cli_online_cores(void)
{
	long n = sysconf(_SC_NPROCESSORS_ONLN);
	return n < 1 ? 1 : (int)n;
}

#endif
