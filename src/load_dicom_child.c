/*
 * load_dicom_child.c - the DICOM loader's reader process: the fork, the
 * shared mapping its verdict comes back in, the memfd its voxels come
 * back in, the wait, and the parent's side of a load (the memfd mapped
 * read-only and converted). load_dicom.cpp, above it, runs all of its
 * GDCM work through cb__dicom_isolated; this file needs neither GDCM nor
 * C++, and knows nothing of DICOM but the verdict's layout.
 *
 * Why a process: GDCM, as Debian builds it, asserts (and so aborts the
 * process) on some malformed files (a fuzzed file meta header, a bad item
 * length), and leaks on some corrupt JPEG-LS streams; a volume server
 * must not die or grow for a bad file in its directory. The child writes
 * its result to sh (a shared mapping) and exits with _exit; the parent
 * waits (at most READER_SECONDS) and turns a crash into an error naming
 * the file being read.
 */
#include "load_dicom.h"

#include <errno.h>
#include <signal.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

enum { READER_SECONDS = 1800 };

cb__dicom_shared *cb__dicom_shared_map(size_t bytes)
{
	void *p = mmap(NULL, bytes, PROT_READ | PROT_WRITE,
		       MAP_SHARED | MAP_ANONYMOUS, -1, 0);
	return p == MAP_FAILED ? NULL : (cb__dicom_shared *)p;
}

void cb__dicom_shared_unmap(cb__dicom_shared *sh, size_t bytes)
{
	munmap(sh, bytes);
}

int cb__dicom_isolated(const char *dir, cb__dicom_shared *sh, int keep_fd,
		       cb__dicom_work work, void *ctx, cb_error *err)
{
	const pid_t pid = fork();
	if (pid < 0)
		return cb_error_set(err, CB_E_NOMEM,
				    "%s: cannot start the DICOM reader "
				    "process: %s",
				    dir, strerror(errno));
	if (pid == 0) {
		/* an abort here is expected now and then: no core file */
		const struct rlimit no_core = {0, 0};
		setrlimit(RLIMIT_CORE, &no_core);
		/* Not the parent's descriptors (a server's client sockets):
		 * a socket the parent closes must not stay open here while
		 * the reader runs. The result goes back through sh, a shared
		 * mapping, and keep_fd (the voxels' memfd, or -1); stderr
		 * stays for GDCM's words. */
		if (keep_fd > 3)
			close_range(3, (unsigned)keep_fd - 1, 0);
		close_range(keep_fd >= 3 ? (unsigned)keep_fd + 1 : 3, ~0U, 0);
		sh->rc = work(ctx, sh, keep_fd);
		_exit(0);
	}
	int status = 0;
	const struct timespec tick = {0, 2000000}; /* 2 ms */
	for (long ticks = 0;; ticks++) {
		const pid_t w = waitpid(pid, &status, WNOHANG);
		if (w == pid)
			break;
		if (w < 0 && errno != EINTR)
			return cb_error_set(err, CB_E_IO,
					    "%s: lost the DICOM reader "
					    "process: %s",
					    dir, strerror(errno));
		if (ticks >= READER_SECONDS * 500L) {
			kill(pid, SIGKILL);
			waitpid(pid, &status, 0);
			return cb_error_set(err, CB_E_IO,
					    "%s: the DICOM reader took more "
					    "than %d s (at %s); stopped",
					    dir, READER_SECONDS, sh->current);
		}
		nanosleep(&tick, NULL);
	}
	if (WIFSIGNALED(status))
		return cb_error_set(
		    err, CB_E_FORMAT,
		    "%s: GDCM crashed (signal %d, %s) reading %s: a malformed "
		    "DICOM file; refused",
		    dir, WTERMSIG(status), strsignal(WTERMSIG(status)),
		    sh->current[0] ? sh->current : "the files' headers");
	if (!WIFEXITED(status) || WEXITSTATUS(status) != 0)
		return cb_error_set(err, CB_E_FORMAT,
				    "%s: the DICOM reader failed (exit %d)",
				    dir, WEXITSTATUS(status));
	if (sh->rc && err)
		*err = sh->err;
	return sh->rc;
}

cb__source cb__dicom_source(const cb__dicom_shared *sh, const char *dir,
			    const char *name)
{
	cb__source src = {0};
	memcpy(src.affine, sh->affine, sizeof src.affine);
	src.orientation_from = "dicom";
	src.path = dir;
	src.name = name ? name : sh->name;
	memcpy(src.dims, sh->dims, sizeof src.dims);
	memcpy(src.spacing, sh->spacing, sizeof src.spacing);
	src.type = (cb__stype)sh->type;
	src.slope = sh->slope;
	src.inter = sh->inter;
	src.window_set = sh->window_set;
	src.window_lo = sh->window_lo;
	src.window_hi = sh->window_hi;
	return src;
}

int cb__dicom_voxels_map(int memfd, size_t bytes, const char *dir, void **mem,
			 cb_error *err)
{
	if (ftruncate(memfd, (off_t)bytes) != 0)
		return cb_error_set(err, CB_E_NOMEM,
				    "%s: no memory for %zu bytes of voxels: %s",
				    dir, bytes, strerror(errno));
	*mem = mmap(NULL, bytes, PROT_READ | PROT_WRITE, MAP_SHARED, memfd, 0);
	if (*mem == MAP_FAILED)
		return cb_error_set(err, CB_E_NOMEM,
				    "%s: cannot map %zu bytes of voxels: %s",
				    dir, bytes, strerror(errno));
	return CB_OK;
}

void cb__dicom_voxels_unmap(void *mem, size_t bytes)
{
	munmap(mem, bytes);
}

/* The rows of a memfd holding file slices [z0, z1) of the source. */
typedef struct held_rows {
	const uint8_t *data;
	size_t row_bytes;
	int ny, z0, z1;
	const char *dir;
} held_rows;

static int held_row(void *ctx, int y, int z, const void **samples,
		    cb_error *err)
{
	const held_rows *m = (const held_rows *)ctx;
	if (z < m->z0 || z >= m->z1) /* convert asks only for the slab's */
		return cb_error_set(err, CB_E_INVALID,
				    "%s: slice %d of the DICOM series was not "
				    "decoded (slices %d..%d were)",
				    m->dir, z, m->z0, m->z1 - 1);
	*samples = m->data + ((size_t)(z - m->z0) * (size_t)m->ny + (size_t)y) *
				 m->row_bytes;
	return CB_OK;
}

int cb__dicom_load_child(const char *dir, const char *name,
			 const cb_load_options *o, size_t *decoded,
			 cb__dicom_work work, void *ctx, cb_volume **out,
			 cb_error *err)
{
	cb__dicom_shared *sh = cb__dicom_shared_map(sizeof(cb__dicom_shared));
	const int memfd = sh ? memfd_create("cuboid-dicom", MFD_CLOEXEC) : -1;
	if (memfd < 0) {
		if (sh)
			munmap(sh, sizeof(cb__dicom_shared));
		return cb_error_set(err, CB_E_NOMEM, "%s: out of memory", dir);
	}
	int rc = cb__dicom_isolated(dir, sh, memfd, work, ctx, err);
	struct stat st;
	void *mem = MAP_FAILED;
	if (!rc && (fstat(memfd, &st) != 0 || (size_t)st.st_size != sh->bytes ||
		    (mem = mmap(NULL, sh->bytes, PROT_READ, MAP_SHARED, memfd,
				0)) == MAP_FAILED))
		rc = cb_error_set(err, CB_E_NOMEM,
				  "%s: cannot map the %zu bytes of voxels the "
				  "DICOM reader decoded",
				  dir, sh->bytes);
	close(memfd);
	if (!rc) {
		if (decoded)
			*decoded = sh->bytes;
		cb__source src = cb__dicom_source(sh, dir, name);
		held_rows m = {(const uint8_t *)mem,
			       (size_t)src.dims[0] * cb__stype_size(src.type),
			       src.dims[1],
			       sh->z0,
			       sh->z1,
			       dir};
		src.row = held_row;
		src.ctx = &m;
		/* rows in any order: a slab is converted as one (from the
		 * slices decoded for it, or from all of them) */
		src.random_access = 1;
		rc = cb__load_source(&src, o, out, err);
		munmap(mem, sh->bytes);
		if (rc && decoded)
			*decoded = 0; /* the contract: 0 failed */
	}
	munmap(sh, sizeof(cb__dicom_shared));
	return rc;
}
