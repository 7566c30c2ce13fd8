/*
 * main.c - cuboidd: flags, signals, and the server's lifetime.
 *
 * Signals. SIGINT, SIGTERM and SIGHUP are blocked before any thread
 * starts, so every thread inherits the mask and none is interrupted; the
 * main thread then waits for them with sigwait(). No handler, no global
 * state. SIGTERM (what service managers and rolling restarts send)
 * drains first: /readyz turns 503 at once, so the load balancer's health
 * checks take this replica out, while every request is still served for
 * --drain-ms; then the server shuts down as on SIGINT. SIGINT (Ctrl-C at
 * a terminal) and a second SIGTERM shut down at once: an operator who
 * asks twice means now. SIGHUP rescans the volume directory in the
 * background (server_reload: new files load, changed ones reload,
 * removed ones go) and the server keeps serving, so a service manager's
 * reload is a reload and a stray hang-up does not kill a server others
 * are using.
 *
 * --mpi. This file is built twice: cuboidd, which links no MPI and, given
 * --mpi, execs cuboidd-mpi beside it with the same arguments before
 * doing anything else (so that `mpirun -n K cuboidd --mpi` works, with
 * mpirun's environment intact for MPI_Init); and cuboidd-mpi
 * (CUBOIDD_MPI), where rank 0 runs the server below with the MPI render
 * backend and every other rank runs mpi_server_work (src/mpi/).
 */
#include "server/server.h"
#ifdef CUBOIDD_MPI
#include "mpi/server_mpi.h"
#endif

#include <errno.h>
#include <limits.h>
#include <signal.h>
#include <stdio.h>
#include <string.h>
#include <sys/resource.h>
#include <time.h>
#include <unistd.h>

#ifndef CUBOIDD_MPI
/* cuboidd --mpi: execs cuboidd-mpi, the sibling of this executable, with
 * argv. Returns only when it cannot (2, with a message). */
static int exec_mpi(char **argv)
{
	char self[PATH_MAX], path[PATH_MAX + 16];
	ssize_t n = readlink("/proc/self/exe", self, sizeof self - 1);
	if (n <= 0) {
		fprintf(stderr, "cuboidd: --mpi: cannot find this executable "
				"(/proc/self/exe)\n");
		return 2;
	}
	self[n] = '\0';
	char *slash = strrchr(self, '/');
	snprintf(path, sizeof path, "%.*s/cuboidd-mpi",
		 slash ? (int)(slash - self) : 1, slash ? self : ".");
	execv(path, argv);
	fprintf(stderr,
		"cuboidd: --mpi runs %s, which cannot be started (%s): make "
		"builds it where Open MPI's mpicc is (scripts/deps.sh "
		"installs openmpi-bin and libopenmpi-dev)\n",
		path, strerror(errno));
	return 2;
}
#endif

/* Every connection is a descriptor, and the hard connection limit sits a
 * margin above --max-conns (http_hard_limit); a default soft RLIMIT_NOFILE
 * of 1024 would make accept() fail first, with no answer at all. Raise the
 * soft limit toward the hard one as far as needed; say so when it cannot
 * reach. */
static void raise_fd_limit(const server_options *o)
{
	struct rlimit rl;
	if (getrlimit(RLIMIT_NOFILE, &rl) != 0)
		return;
	rlim_t want = (rlim_t)o->max_conns + (rlim_t)o->max_conns / 8 + 128;
	if (rl.rlim_cur != RLIM_INFINITY && rl.rlim_cur < want) {
		rl.rlim_cur = rl.rlim_max == RLIM_INFINITY || rl.rlim_max > want
				  ? want
				  : rl.rlim_max;
		setrlimit(RLIMIT_NOFILE, &rl);
		getrlimit(RLIMIT_NOFILE, &rl);
	}
	if (rl.rlim_cur != RLIM_INFINITY && rl.rlim_cur < want)
		fprintf(stderr,
			"cuboidd: only %llu file descriptors (RLIMIT_NOFILE) "
			"for --max-conns %d; connections beyond that are "
			"refused at accept\n",
			(unsigned long long)rl.rlim_cur, o->max_conns);
}

/* Milliseconds on the monotonic clock (a drain must not stretch or end
 * early when the wall clock is set). */
static double mono_ms(void)
{
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return (double)ts.tv_sec * 1000.0 + (double)ts.tv_nsec / 1e6;
}

/* After a SIGTERM: marks s draining and waits drain_ms for the signals of
 * set, still ignoring SIGHUP. Returns early on a second SIGTERM or a
 * SIGINT. */
static void drain(server *s, int drain_ms, const sigset_t *set)
{
	fprintf(stderr,
		"cuboidd: SIGTERM received, draining for %d ms (/readyz "
		"503, still serving)\n",
		drain_ms);
	server_drain(s);
	double end = mono_ms() + drain_ms;
	for (;;) {
		long long left = (long long)(end - mono_ms()) + 1;
		if (left <= 1)
			return;
		struct timespec ts = {(time_t)(left / 1000),
				      (long)(left % 1000) * 1000000L};
		int sig = sigtimedwait(set, NULL, &ts);
		if (sig == SIGTERM || sig == SIGINT) {
			fprintf(stderr,
				"cuboidd: %s during the drain: "
				"stopping now\n",
				sig == SIGINT ? "SIGINT" : "SIGTERM");
			return;
		}
		/* SIGHUP, EINTR: keep waiting; EAGAIN: the time is up,
		 * which the next turn sees. */
	}
}

int main(int argc, char **argv)
{
#ifndef CUBOIDD_MPI
	for (int i = 1; i < argc; i++)
		if (strcmp(argv[i], "--mpi") == 0)
			return exec_mpi(argv);
#endif
	server_options o;
	server_options_default(&o);
	char err[1024] = "";
	int rc = server_options_parse(&o, argc, argv, stdout, err, sizeof err);
	if (rc == 1)
		return 0;
	if (rc == 2) {
		fprintf(stderr, "cuboidd: %s\n", err);
		return 2;
	}

	sigset_t set;
	sigemptyset(&set);
	sigaddset(&set, SIGINT);
	sigaddset(&set, SIGTERM);
	sigaddset(&set, SIGHUP);
	pthread_sigmask(SIG_BLOCK, &set, NULL);
	/* A client that hangs up mid-reply must not kill the server
	 * (libmicrohttpd sends with MSG_NOSIGNAL; this covers the rest). */
	signal(SIGPIPE, SIG_IGN);
#ifdef CUBOIDD_MPI
	/* after the mask: MPI's own threads inherit it */
	mpi_server *m = mpi_server_init(&argc, &argv, &o, err, sizeof err);
	if (!m) {
		fprintf(stderr, "cuboidd: %s\n", err);
		return 1;
	}
	if (mpi_server_rank(m) != 0) {
		/* a worker: mpirun's SIGTERM ends it as any process */
		pthread_sigmask(SIG_UNBLOCK, &set, NULL);
		return mpi_server_work(m, &o);
	}
	mpi_server_configure(m, &o);
#endif
	raise_fd_limit(&o);

	server *s = server_start(&o, stderr, err, sizeof err);
	if (!s) {
		fprintf(stderr, "cuboidd: %s\n", err);
#ifdef CUBOIDD_MPI
		mpi_server_abort(m, "the server did not start");
#endif
		return 1;
	}
#ifdef CUBOIDD_MPI
	mpi_server_loaded(m);
#endif
	/* The one line on stdout: scripts and tests read the port here. */
	const char *host = o.listen;
	int v6 = strchr(host, ':') != NULL;
	printf("cuboidd: listening on http://%s%s%s:%d/\n", v6 ? "[" : "", host,
	       v6 ? "]" : "", server_port(s));
	fflush(stdout);

	int sig = 0;
	for (;;) {
		if (sigwait(&set, &sig) != 0)
			continue;
		if (sig != SIGHUP)
			break;
		if (o.backend && o.backend->fixed_volumes)
			fprintf(stderr, "cuboidd: SIGHUP ignored: %s\n",
				o.backend->fixed_volumes);
		else
			fprintf(stderr, "cuboidd: SIGHUP received: rescanning "
					"the volumes; still serving\n");
		server_reload(s);
	}
	if (sig == SIGTERM && o.drain_ms > 0)
		drain(s, o.drain_ms, &set);
	else
		fprintf(stderr, "cuboidd: %s received, shutting down\n",
			sig == SIGINT ? "SIGINT" : "SIGTERM");
	server_shutdown(s);
	fprintf(stderr, "cuboidd: stopped\n");
#ifdef CUBOIDD_MPI
	return mpi_server_finish(m, 0);
#else
	return 0;
#endif
}
