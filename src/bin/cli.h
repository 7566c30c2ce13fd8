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

static inline double cli_double(const char *prog, const char *opt,
				const char *s)
{
	char *end;
	errno = 0;
	double v = strtod(s, &end);
	if (end == s || *end || errno || !isfinite(v))
		cli_bad(prog, opt, s, "not a finite number");
	return v;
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

/* Parses "AxB" or "AxBxC" (count = 2 or 3) of positive integers. */
static inline void cli_dims(const char *prog, const char *opt, const char *s,
			    int count, int *out)
{
	const char *p = s;
	for (int k = 0; k < count; k++) {
		char *end;
		errno = 0;
		long v = strtol(p, &end, 10);
		if (end == p || errno || v < 1 || v > 16384)
			cli_bad(prog, opt, s,
				count == 2 ? "expected WxH, sides 1..16384"
					   : "expected XxYxZ, sides 1..16384");
		out[k] = (int)v;
		p = end;
		if (k + 1 < count) {
			if (*p != 'x')
				cli_bad(prog, opt, s,
					"expected 'x' between sides");
			p++;
		}
	}
	if (*p)
		cli_bad(prog, opt, s, "trailing characters");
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
