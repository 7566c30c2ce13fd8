/*
 * bounds.c - the machine's own bounds for docs/BENCHMARKS.md, on one core:
 *
 *   seq_read_gbs    sequential read bandwidth over a buffer far larger than
 *                   the L3 (the best a volume walk along x can stream);
 *   line_stride_ns  one byte read from each successive cache line in an
 *                   order the prefetcher cannot follow (pseudo-random lines
 *                   of a large buffer, independent loads): what a sample
 *                   costs when every sample misses and the core overlaps
 *                   as many misses as it can;
 *   chase_ns        dependent loads (pointer chasing over random lines):
 *                   the full latency of one miss to memory.
 *
 * A sample of a one-byte volume reads one byte, so a traversal whose
 * samples always miss is bound by line_stride_ns per sample, and one whose
 * samples all hit in L1 by the compute loop (measured by cuboid-bench on a
 * volume that fits in L1, see bench/run-bounds.sh).
 *
 *   build/bounds [MiB]     (default 1024)
 *
 * Prints one JSON object. Timing is the median of 5 passes.
 */
#define _GNU_SOURCE
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <time.h>

static double now_s(void)
{
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return (double)ts.tv_sec + (double)ts.tv_nsec * 1e-9;
}

static int cmp_double(const void *a, const void *b)
{
	double x = *(const double *)a, y = *(const double *)b;
	return (x > y) - (x < y);
}

/* xorshift64*: a fixed, repeatable pseudo-random sequence. */
static uint64_t next_rand(uint64_t *s)
{
	*s ^= *s >> 12;
	*s ^= *s << 25;
	*s ^= *s >> 27;
	return *s * 2685821657736338717ull;
}

#define PASSES 5
#define LINE 64

int main(int argc, char **argv)
{
	size_t mib = argc > 1 ? strtoul(argv[1], NULL, 10) : 1024;
	if (mib < 64 || mib > 16384) {
		fprintf(stderr, "bounds: MiB must be in 64..16384\n");
		return 2;
	}
	size_t bytes = mib << 20, lines = bytes / LINE;
	uint8_t *buf = aligned_alloc(1 << 21, bytes);
	uint32_t *order = malloc(lines * sizeof *order);
	if (!buf || !order) {
		fprintf(stderr, "bounds: out of memory for %zu MiB\n", mib);
		return 1;
	}
	/* Huge pages, as cuboid's volumes get: the random-line figures then
	 * measure the caches and memory, not 4 KiB TLB misses. */
	madvise(buf, bytes, MADV_HUGEPAGE);
	memset(buf, 1, bytes);

	/* A random cyclic permutation of the lines (Sattolo), used both as
	 * an access order and, stored in the lines, as a chase. */
	for (size_t i = 0; i < lines; i++)
		order[i] = (uint32_t)i;
	uint64_t seed = 0x9e3779b97f4a7c15ull;
	for (size_t i = lines - 1; i > 0; i--) {
		size_t j = next_rand(&seed) % i;
		uint32_t t = order[i];
		order[i] = order[j];
		order[j] = t;
	}

	double t_seq[PASSES], t_stride[PASSES], t_chase[PASSES];
	volatile uint64_t sink = 0;
	for (int p = 0; p < PASSES; p++) {
		/* Sequential: sum 8-byte words (the compiler vectorises). */
		const uint64_t *w = (const uint64_t *)buf;
		uint64_t sum = 0;
		double t0 = now_s();
		for (size_t i = 0; i < bytes / 8; i++)
			sum += w[i];
		t_seq[p] = now_s() - t0;
		sink += sum;

		/* Independent loads, one per random line. */
		sum = 0;
		t0 = now_s();
		for (size_t i = 0; i < lines; i++)
			sum += buf[(size_t)order[i] * LINE];
		t_stride[p] = (now_s() - t0) / (double)lines;
		sink += sum;
	}
	/* Chase: line k holds the index of the line after it in the cycle. */
	for (size_t i = 0; i < lines; i++)
		memcpy(buf + (size_t)order[i] * LINE, &order[(i + 1) % lines],
		       sizeof(uint32_t));
	size_t steps = lines < (1u << 22) ? lines : (1u << 22);
	for (int p = 0; p < PASSES; p++) {
		uint32_t at = order[0];
		double t0 = now_s();
		for (size_t i = 0; i < steps; i++)
			memcpy(&at, buf + (size_t)at * LINE, sizeof at);
		t_chase[p] = (now_s() - t0) / (double)steps;
		sink += at;
	}
	qsort(t_seq, PASSES, sizeof(double), cmp_double);
	qsort(t_stride, PASSES, sizeof(double), cmp_double);
	qsort(t_chase, PASSES, sizeof(double), cmp_double);
	printf("{\"buffer_mib\": %zu, \"seq_read_gbs\": %.2f, "
	       "\"line_stride_ns\": %.2f, \"chase_ns\": %.1f, \"sink\": %llu}\n",
	       mib, (double)bytes / t_seq[PASSES / 2] * 1e-9,
	       t_stride[PASSES / 2] * 1e9, t_chase[PASSES / 2] * 1e9,
	       (unsigned long long)(sink & 1));
	free(order);
	free(buf);
	return 0;
}
