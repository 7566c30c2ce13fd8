/*
 * main.c - cuboidd: flags, signals, and the server's lifetime.
 *
 * Signals. SIGINT and SIGTERM are blocked before any thread starts, so
 * every thread inherits the mask and none is interrupted; the main thread
 * then waits for them with sigwait(). No handler, no global state.
 */
#include "server/server.h"

#include <signal.h>
#include <stdio.h>
#include <string.h>

int main(int argc, char **argv)
{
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
	pthread_sigmask(SIG_BLOCK, &set, NULL);
	/* A client that hangs up mid-reply must not kill the server
	 * (libmicrohttpd sends with MSG_NOSIGNAL; this covers the rest). */
	signal(SIGPIPE, SIG_IGN);

	server *s = server_start(&o, stderr, err, sizeof err);
	if (!s) {
		fprintf(stderr, "cuboidd: %s\n", err);
		return 1;
	}
	/* The one line on stdout: scripts and tests read the port here. */
	const char *host = o.listen;
	int v6 = strchr(host, ':') != NULL;
	printf("cuboidd: listening on http://%s%s%s:%d/\n", v6 ? "[" : "", host,
	       v6 ? "]" : "", server_port(s));
	fflush(stdout);

	int sig = 0;
	while (sigwait(&set, &sig) != 0)
		;
	fprintf(stderr, "cuboidd: %s received, shutting down\n",
		sig == SIGINT ? "SIGINT" : "SIGTERM");
	server_shutdown(s);
	fprintf(stderr, "cuboidd: stopped\n");
	return 0;
}
