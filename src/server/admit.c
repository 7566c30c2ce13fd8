/*
 * admit.c - the frame budget of bytes and slots (see admit.h).
 *
 * The clients that hold something are a list of entries, each with a
 * reference per ticket; an entry is freed with its last ticket, so the
 * list is never longer than the frames in flight.
 */
#include "server/admit.h"

#include <pthread.h>
#include <stdlib.h>
#include <string.h>

typedef struct client {
	struct client *next;
	admit_key key;
	long long bytes;
	int slots;
	int tickets;
} client;

struct admit {
	pthread_mutex_t mutex;
	admit_limits lim;
	client *clients;
	long long bytes, frames;
	long long refused_bytes, refused_client;
};

struct admit_ticket {
	admit *owner;
	client *who;
	long long bytes;
	int slot; /* still holds its slot */
};

admit *admit_create(const admit_limits *lim)
{
	admit *a = calloc(1, sizeof *a);
	if (!a)
		return NULL;
	pthread_mutex_init(&a->mutex, NULL);
	a->lim = *lim;
	return a;
}

void admit_free(admit *a)
{
	if (!a)
		return;
	while (a->clients) {
		/* Only after a programming error (a ticket not released):
		 * free the entries rather than leak them. */
		client *next = a->clients->next;
		free(a->clients);
		a->clients = next;
	}
	pthread_mutex_destroy(&a->mutex);
	free(a);
}

static client *find_client(admit *a, const admit_key *k)
{
	for (client *c = a->clients; c; c = c->next)
		if (memcmp(c->key.bytes, k->bytes, sizeof k->bytes) == 0)
			return c;
	return NULL;
}

int admit_take(admit *a, const admit_key *k, long long bytes,
	       admit_ticket **out)
{
	*out = NULL;
	admit_ticket *t = calloc(1, sizeof *t);
	if (!t)
		return ADMIT_NOMEM;
	pthread_mutex_lock(&a->mutex);
	client *c = find_client(a, k);
	int why = ADMIT_OK;
	if (a->bytes + bytes > a->lim.bytes)
		why = ADMIT_BYTES;
	else if (c && c->bytes + bytes > a->lim.client_bytes)
		why = ADMIT_CLIENT_BYTES;
	else if (!c && bytes > a->lim.client_bytes)
		why = ADMIT_CLIENT_BYTES;
	else if (c && c->slots + 1 > a->lim.client_slots)
		why = ADMIT_CLIENT_SLOTS;
	if (why == ADMIT_OK && !c) {
		c = calloc(1, sizeof *c);
		if (c) {
			c->key = *k;
			c->next = a->clients;
			a->clients = c;
		} else {
			why = ADMIT_NOMEM;
		}
	}
	if (why == ADMIT_OK) {
		c->bytes += bytes;
		c->slots++;
		c->tickets++;
		a->bytes += bytes;
		a->frames++;
		t->owner = a;
		t->who = c;
		t->bytes = bytes;
		t->slot = 1;
	} else if (why == ADMIT_BYTES) {
		a->refused_bytes++;
	} else if (why != ADMIT_NOMEM) {
		a->refused_client++;
	}
	pthread_mutex_unlock(&a->mutex);
	if (why != ADMIT_OK) {
		free(t);
		return why;
	}
	*out = t;
	return ADMIT_OK;
}

/* Gives back `bytes` of t's and, when drop_slot, its slot. Under the
 * mutex. */
static void give_back(admit_ticket *t, long long bytes, int drop_slot)
{
	admit *a = t->owner;
	t->bytes -= bytes;
	t->who->bytes -= bytes;
	a->bytes -= bytes;
	if (drop_slot && t->slot) {
		t->slot = 0;
		t->who->slots--;
	}
}

void admit_rendered(admit_ticket *t, long long keep)
{
	if (!t)
		return;
	admit *a = t->owner;
	pthread_mutex_lock(&a->mutex);
	if (keep < 0)
		keep = 0;
	give_back(t, keep < t->bytes ? t->bytes - keep : 0, 1);
	pthread_mutex_unlock(&a->mutex);
}

void admit_release(admit_ticket *t)
{
	if (!t)
		return;
	admit *a = t->owner;
	pthread_mutex_lock(&a->mutex);
	give_back(t, t->bytes, 1);
	a->frames--;
	client *c = t->who;
	if (--c->tickets == 0) {
		client **p = &a->clients;
		while (*p != c)
			p = &(*p)->next;
		*p = c->next;
		free(c);
	}
	pthread_mutex_unlock(&a->mutex);
	free(t);
}

void admit_snapshot(admit *a, admit_counts *out)
{
	pthread_mutex_lock(&a->mutex);
	out->bytes_held = a->bytes;
	out->frames_held = a->frames;
	out->refused_bytes = a->refused_bytes;
	out->refused_client = a->refused_client;
	pthread_mutex_unlock(&a->mutex);
}

const admit_limits *admit_get_limits(const admit *a)
{
	return &a->lim;
}
