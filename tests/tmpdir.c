/* tmpdir.c - see tmpdir.h. */
#include "tmpdir.h"

#include <ftw.h>
#include <stdio.h>
#include <stdlib.h>
#include <sys/stat.h>

static int rm_entry(const char *path, const struct stat *sb, int flag,
		    struct FTW *ftw)
{
	(void)sb;
	(void)flag;
	(void)ftw;
	return remove(path);
}

int test_tmpdir_make(char *buf, size_t size, const char *tag)
{
	const char *base = getenv("TMPDIR");
	snprintf(buf, size, "%s/cuboid-test-%s-XXXXXX",
		 base && *base ? base : "/tmp", tag);
	return mkdtemp(buf) ? 0 : -1;
}

int test_tmpdir_remove(const char *dir)
{
	return nftw(dir, rm_entry, 16, FTW_DEPTH | FTW_PHYS);
}
