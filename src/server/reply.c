/*
 * reply.c - the JSON reply builders that handlers.c and frames.c share
 * (reply.h: why they sit below both).
 */
#include "server/reply.h"

#include <stdarg.h>
#include <stdio.h>
#include <string.h>

void server_reply_error(http_reply *rep, int status, const char *fmt, ...)
{
	char msg[600];
	va_list ap;
	va_start(ap, fmt);
	vsnprintf(msg, sizeof msg, fmt, ap);
	va_end(ap);
	cJSON *o = cJSON_CreateObject();
	char *text = NULL;
	if (o && cJSON_AddStringToObject(o, "error", msg))
		text = cJSON_PrintUnformatted(o);
	cJSON_Delete(o);
	if (text) {
		http_reply_take(rep, status, "application/json", text,
				strlen(text));
	} else {
		static const char oom[] = "{\"error\": \"out of memory\"}";
		http_reply_clear(rep);
		rep->status = status;
		snprintf(rep->content_type, sizeof rep->content_type,
			 "application/json");
		rep->body = (void *)oom;
		rep->body_len = sizeof oom - 1;
	}
	http_reply_header(rep, "Cache-Control", "no-store");
}

int server_reply_json(http_reply *rep, int status, cJSON *doc,
		      const char *cache)
{
	char *text = doc ? cJSON_PrintUnformatted(doc) : NULL;
	cJSON_Delete(doc);
	if (!text) {
		server_reply_error(rep, 500, "out of memory");
		return HTTP_REPLY_NOW;
	}
	http_reply_take(rep, status, "application/json", text, strlen(text));
	http_reply_header(rep, "Cache-Control", "%s", cache);
	return HTTP_REPLY_NOW;
}
