/*
 * http_util.c - the parts of the HTTP layer that need no socket: reply
 * construction, status texts, percent-decoding and entity-tag matching.
 * Kept apart from http.c so that they are unit-testable without a daemon.
 */
#include "server/http.h"

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

void http_reply_init(http_reply *rep)
{
	memset(rep, 0, sizeof *rep);
	rep->status = 500;
	rep->render_ms = rep->encode_ms = -1;
}

int http_reply_header(http_reply *rep, const char *name, const char *fmt, ...)
{
	if (rep->nheaders >= HTTP_MAX_HEADERS ||
	    strlen(name) >= sizeof rep->headers[0].name)
		return -1;
	http_header *h = &rep->headers[rep->nheaders];
	va_list ap;
	va_start(ap, fmt);
	int n = vsnprintf(h->value, sizeof h->value, fmt, ap);
	va_end(ap);
	if (n < 0 || (size_t)n >= sizeof h->value)
		return -1;
	snprintf(h->name, sizeof h->name, "%s", name);
	rep->nheaders++;
	return 0;
}

void http_reply_clear(http_reply *rep)
{
	if (rep->body && rep->body_free)
		rep->body_free(rep->body);
	rep->body = NULL;
	rep->body_free = NULL;
	rep->body_len = 0;
	void (*release)(void *) = rep->on_release;
	rep->on_release = NULL;
	if (release)
		release(rep->release_cls);
	rep->release_cls = NULL;
}

void http_reply_take(http_reply *rep, int status, const char *content_type,
		     void *buf, size_t len)
{
	http_reply_clear(rep);
	rep->status = status;
	snprintf(rep->content_type, sizeof rep->content_type, "%s",
		 content_type ? content_type : "");
	rep->body = buf;
	rep->body_len = len;
	rep->body_free = free;
}

int http_reply_copy(http_reply *rep, int status, const char *content_type,
		    const void *data, size_t len)
{
	void *buf = malloc(len ? len : 1);
	if (!buf) {
		http_reply_clear(rep);
		rep->status = 500;
		rep->content_type[0] = '\0';
		return -1;
	}
	if (len)
		memcpy(buf, data, len);
	http_reply_take(rep, status, content_type, buf, len);
	return 0;
}

const char *http_status_text(int status)
{
	switch (status) {
	case 200:
		return "OK";
	case 304:
		return "Not Modified";
	case 400:
		return "Bad Request";
	case 404:
		return "Not Found";
	case 405:
		return "Method Not Allowed";
	case 413:
		return "Content Too Large";
	case 414:
		return "URI Too Long";
	case 431:
		return "Request Header Fields Too Large";
	case 499:
		return "Client Closed Request";
	case 500:
		return "Internal Server Error";
	case 503:
		return "Service Unavailable";
	case 504:
		return "Gateway Timeout";
	default:
		return "";
	}
}

static int hexval(int c)
{
	if (c >= '0' && c <= '9')
		return c - '0';
	if (c >= 'a' && c <= 'f')
		return c - 'a' + 10;
	if (c >= 'A' && c <= 'F')
		return c - 'A' + 10;
	return -1;
}

long http_unescape(const char *src, size_t len, int plus_space, char *out,
		   size_t outcap)
{
	size_t o = 0;
	for (size_t i = 0; i < len; i++) {
		int c = (unsigned char)src[i];
		if (c == '%') {
			if (i + 2 >= len)
				return -1;
			int hi = hexval((unsigned char)src[i + 1]);
			int lo = hexval((unsigned char)src[i + 2]);
			if (hi < 0 || lo < 0)
				return -1;
			c = hi * 16 + lo;
			i += 2;
		} else if (c == '+' && plus_space) {
			c = ' ';
		}
		/* A NUL would silently cut the string short everywhere after
		 * this point: refuse it here. */
		if (c == 0 || o + 1 >= outcap)
			return -1;
		out[o++] = (char)c;
	}
	if (o >= outcap)
		return -1;
	out[o] = '\0';
	return (long)o;
}

/* Skips optional whitespace (RFC 9110 OWS). */
static const char *skip_ows(const char *s)
{
	while (*s == ' ' || *s == '\t')
		s++;
	return s;
}

int http_etag_match(const char *inm, const char *etag)
{
	if (!inm || !etag)
		return 0;
	size_t elen = strlen(etag);
	const char *s = skip_ows(inm);
	if (*s == '*')
		return *skip_ows(s + 1) == '\0';
	while (*s) {
		s = skip_ows(s);
		/* If-None-Match uses the weak comparison: W/"x" matches "x". */
		if (s[0] == 'W' && s[1] == '/')
			s += 2;
		if (*s != '"')
			return 0; /* malformed list: no match, render */
		const char *end = strchr(s + 1, '"');
		if (!end)
			return 0;
		size_t tlen = (size_t)(end - s) + 1;
		if (tlen == elen && memcmp(s, etag, elen) == 0)
			return 1;
		s = skip_ows(end + 1);
		if (*s == ',')
			s++;
		else if (*s)
			return 0;
	}
	return 0;
}
