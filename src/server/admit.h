/*
 * admit.h - admission of frames by what they hold: bytes of memory (the
 * frame's pixels and its encoded image, from admission until the last
 * byte of its reply is sent or the reply is dropped) and render slots
 * (from admission until its render ends), server-wide and per client.
 *
 * Why: a frame's memory outlives its render. A client that asks for big
 * frames and reads them slowly keeps their images in memory; without a
 * budget only --max-conns times the frame size bounds that. And one
 * client's share of the slots and bytes is capped, so that its frames
 * cannot crowd out everyone else's (docs/RELIABILITY.md, "Limits").
 *
 * The client is an opaque key (the HTTP layer's address bytes); nothing
 * here knows HTTP or rendering. Thread-safe: one mutex, a few additions
 * and a walk of the clients that hold something (at most the frames in
 * flight).
 */
#ifndef CUBOIDD_ADMIT_H
#define CUBOIDD_ADMIT_H

#include <stddef.h>

typedef struct admit admit;

/* Who asks: compared bytewise. */
typedef struct admit_key {
	unsigned char bytes[17];
} admit_key;

/* One admitted frame's hold on the budget. */
typedef struct admit_ticket admit_ticket;

typedef struct admit_limits {
	long long bytes;	/* all frames together */
	long long client_bytes; /* one client's frames together */
	int client_slots;	/* one client's frames admitted, not yet
				   rendered */
} admit_limits;

/* Why admit_take refused (0: it did not). */
enum {
	ADMIT_OK = 0,
	ADMIT_BYTES,	    /* the server-wide byte budget is spent */
	ADMIT_CLIENT_BYTES, /* this client's share of the bytes is */
	ADMIT_CLIENT_SLOTS, /* this client holds its share of slots */
	ADMIT_NOMEM	    /* no memory for the bookkeeping */
};

/* The budget with these limits (each >= 1). NULL when out of memory. */
admit *admit_create(const admit_limits *lim);

/* Frees a (NULL allowed). Every ticket must have been released. */
void admit_free(admit *a);

/* Takes bytes and one slot for client k. Returns ADMIT_OK with *out
 * set, or the reason it would exceed a limit (nothing taken). */
int admit_take(admit *a, const admit_key *k, long long bytes,
	       admit_ticket **out);

/* The render is over: gives back the ticket's slot and all but keep of
 * its bytes (keep <= what it holds: the encoded reply that is still to
 * be sent). Once per ticket, before admit_release. */
void admit_rendered(admit_ticket *t, long long keep);

/* Gives back everything the ticket holds and frees it (NULL allowed).
 * Exactly once per ticket, from any thread. */
void admit_release(admit_ticket *t);

/* A reading for /stats: held now, and refused since the start. */
typedef struct admit_counts {
	long long bytes_held, frames_held;
	long long refused_bytes, refused_client;
} admit_counts;
void admit_snapshot(admit *a, admit_counts *out);

/* The limits a was created with. */
const admit_limits *admit_get_limits(const admit *a);

#endif /* CUBOIDD_ADMIT_H */
