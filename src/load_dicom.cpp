/*
 * load_dicom.cpp - a directory of DICOM files as volumes, through GDCM
 * (Debian libgdcm-dev): cb_dicom_list and cb_dicom_load. The one C++ file
 * of the library, beside load_nifti.c and load_nrrd.c: its interface is
 * C (cuboid.h), no C++ exception leaves it, and everything of its own
 * that is not cb_ is in an anonymous namespace (scripts/check-symbols.sh).
 *
 * Order of work, so that a lying header costs nothing:
 *   1. walk the directory (load_dicom_walk.c: subdirectories to a depth
 *      of 8, no symlinked directories, dotfiles skipped, at most
 *      CB_DICOM_MAX_FILES files);
 *   2. gdcm::Scanner reads the headers only (the tags below); files that
 *      are not DICOM, or have no Series Instance UID or Rows (a DICOMDIR,
 *      a report), are skipped; the rest group into series;
 *   3. for the series to load: one size, pixel format and orientation for
 *      every slice, a position for each, the product of the dimensions
 *      within CB_MAX_DIM and the budget (after step 4, which gives the
 *      slab's slices), and for uncompressed transfer
 *      syntaxes a file large enough for its pixel data, before anything
 *      is allocated for voxels;
 *   4. slices sorted by position along the normal of Image Orientation
 *      (Patient) (the cross product of its row and column directions),
 *      the gaps even (1 % of the spacing), the stack straight (no gantry
 *      tilt); the checks of steps 3 and 4 are load_dicom_slices.c's, on
 *      the values read here;
 *   5. gdcm::ImageReader decodes each slice (raw, JPEG lossless, JPEG-LS,
 *      JPEG 2000, RLE: what GDCM decodes) straight into one buffer, a
 *      memfd; then the shared conversion (load_convert.c). A slab load
 *      (cb_load_options.slices_set) decodes only the sorted slices that
 *      hold the slab (cb__source_slab_rows: a contiguous range when
 *      storage z comes from the slice axis, flipped or not; every slice
 *      when it comes from an in-plane axis), after a first pass that
 *      decodes and drops each slice for the whole series' window when
 *      the series is not uint8 and neither the caller nor Window
 *      Center/Width gives one.
 * cb_volume_probe (cb__dicom_probe) runs steps 1 to 4 alone. The budget
 * is checked on what step 5 decodes (a slab's slices).
 * Steps 1 to 5 run in a child process (load_dicom_child.c, which forks
 * it, waits for it and maps its memfd; isolated and reader_work at the
 * end of the namespace): Debian's GDCM aborts on an assertion for some
 * malformed files, and that must not take the server with it. Only the
 * conversion runs in the caller's process, on the memfd mapped
 * read-only, with the caller's allocator.
 *
 * World: DICOM's patient frame is LPS; the affine is RAS+ (cb__dicom_frame
 * in load_dicom_slices.c).
 */
#include "load_dicom.h"

#include <gdcmCommand.h>
#include <gdcmImage.h>
#include <gdcmImageReader.h>
#include <gdcmPixelFormat.h>
#include <gdcmProgressEvent.h>
#include <gdcmReader.h>
#include <gdcmScanner.h>
#include <gdcmTag.h>
#include <gdcmTransferSyntax.h>

#include <algorithm>
#include <cerrno>
#include <cctype>
#include <climits>
#include <cstdio>
#include <cstring>
#include <exception>
#include <map>
#include <new>
#include <set>
#include <string>
#include <sys/stat.h>
#include <vector>

namespace
{

const gdcm::Tag SERIES_DESC(0x0008, 0x103e), SERIES_UID(0x0020, 0x000e),
    SERIES_NUM(0x0020, 0x0011), IPP(0x0020, 0x0032), IOP(0x0020, 0x0037),
    SPP(0x0028, 0x0002), FRAMES(0x0028, 0x0008), ROWS(0x0028, 0x0010),
    COLS(0x0028, 0x0011), PIX_SP(0x0028, 0x0030), BITS_ALLOC(0x0028, 0x0100),
    BITS_STORED(0x0028, 0x0101), PIX_REP(0x0028, 0x0103), WIN_C(0x0028, 0x1050),
    WIN_W(0x0028, 0x1051), INTER(0x0028, 0x1052), SLOPE(0x0028, 0x1053),
    THICK(0x0018, 0x0050);

typedef std::vector<std::string> names;

/* The files under dir into out (cb__dicom_walk). */
int walk(const char *dir, names &out, cb_error *err)
{
	struct held {
		char **v = NULL;
		size_t n = 0;
		~held()
		{
			cb__dicom_walk_free(v, n);
		}
	} w;
	int rc = cb__dicom_walk(dir, &w.v, &w.n, err);
	if (!rc)
		out.assign(w.v, w.v + w.n);
	return rc;
}

/* A scanned value without DICOM's padding ("" when missing). */
std::string value(const gdcm::Scanner &s, const std::string &f,
		  const gdcm::Tag &t)
{
	const char *v = s.GetValue(f.c_str(), t);
	std::string r = v ? v : "";
	while (!r.empty() && (r.back() == ' ' || r.back() == '\0'))
		r.pop_back();
	size_t b = r.find_first_not_of(' ');
	return b == std::string::npos ? "" : r.substr(b);
}

/* load_dicom_slices.c's numbers and names, of a std::string. */
int decimals(const std::string &v, double *d, int n)
{
	return cb__dicom_decimals(v.c_str(), d, n);
}

long integer(const std::string &v, long def)
{
	return cb__dicom_integer(v.c_str(), def);
}

const char *base(const char *p)
{
	return cb__dicom_base(p);
}

const char *base(const std::string &p)
{
	return cb__dicom_base(p.c_str());
}
/* A volume name from free text: letters, digits, '.', '-', '_'; every
 * other run of characters one '_', none at the ends. */
std::string sanitise(const std::string &s)
{
	std::string r;
	for (unsigned char ch : s) {
		if (std::isalnum(ch) || ch == '.' || ch == '-' || ch == '_')
			r += (char)ch;
		else if (!r.empty() && r.back() != '_')
			r += '_';
	}
	while (!r.empty() && r.back() == '_')
		r.pop_back();
	if (r.size() > 100)
		r.resize(100);
	return r;
}

struct series {
	std::string uid, description;
	long number;
	names files;
	std::string name;
};

/* Everything step 2 knows of a directory. */
struct scan {
	gdcm::Scanner scanner;
	std::vector<series> list;
};

/* The reader process's verdict (load_dicom_child.c). */
typedef cb__dicom_shared shared;

/* Offset of the cb_dicom_series array after the struct. */
const size_t SHARED_LIST = (sizeof(shared) + 63) / 64 * 64;

void current(shared *sh, const std::string &file)
{
	snprintf(sh->current, sizeof sh->current, "%s", base(file));
}

/* Names in sh->current the file gdcm::Scanner reads: it reports
 * progress after each file, so the next one is being read. */
class scan_watch : public gdcm::Command
{
      public:
	scan_watch(shared *s, const names *f) : sh(s), files(f)
	{
	}
	void Execute(gdcm::Subject *, const gdcm::Event &) override
	{
		next();
	}
	void Execute(const gdcm::Subject *, const gdcm::Event &) override
	{
		next();
	}

      private:
	void next()
	{
		if (++done < files->size())
			current(sh, (*files)[done]);
	}
	shared *sh;
	const names *files;
	size_t done = 0;
};

int scan_dir(const char *dir, scan &sc, shared *sh, cb_error *err)
{
	struct stat st;
	if (stat(dir, &st) != 0)
		return cb_error_set(err, CB_E_IO, "%s: %s", dir,
				    strerror(errno));
	if (!S_ISDIR(st.st_mode))
		return cb_error_set(err, CB_E_IO, "%s: not a directory", dir);
	names files;
	int rc = walk(dir, files, err);
	if (rc)
		return rc;
	/* Name order: the first file of a series (the one messages compare
	 * with) does not depend on the file system's directory order. */
	std::sort(files.begin(), files.end());
	const gdcm::Tag tags[] = {
	    SERIES_DESC, SERIES_UID,  SERIES_NUM, IPP,	 IOP,
	    SPP,	 FRAMES,      ROWS,	  COLS,	 PIX_SP,
	    BITS_ALLOC,	 BITS_STORED, PIX_REP,	  WIN_C, WIN_W,
	    INTER,	 SLOPE,	      THICK};
	for (const gdcm::Tag &t : tags)
		sc.scanner.AddTag(t);
	if (!files.empty())
		current(sh, files[0]);
	/* the scanner owns the command (gdcm::Subject::AddObserver) */
	sc.scanner.AddObserver(gdcm::ProgressEvent(),
			       new scan_watch(sh, &files));
	if (!files.empty() && !sc.scanner.Scan(files))
		return cb_error_set(err, CB_E_IO,
				    "%s: cannot scan the DICOM files", dir);
	std::map<std::string, size_t> by_uid;
	for (const std::string &f : files) {
		if (!sc.scanner.IsKey(f.c_str()))
			continue;
		std::string uid = value(sc.scanner, f, SERIES_UID);
		if (uid.empty() || value(sc.scanner, f, ROWS).empty())
			continue; /* a DICOMDIR, a report: no image */
		auto it = by_uid.find(uid);
		if (it == by_uid.end()) {
			series s;
			s.uid = uid;
			s.description = value(sc.scanner, f, SERIES_DESC);
			s.number =
			    integer(value(sc.scanner, f, SERIES_NUM), -1);
			it = by_uid.emplace(uid, sc.list.size()).first;
			sc.list.push_back(s);
		}
		sc.list[it->second].files.push_back(f);
	}
	if (sc.list.empty()) /* not a volume, as an unknown extension */
		return cb_error_set(err, CB_E_INVALID,
				    "%s: no DICOM image among its %zu files",
				    dir, files.size());
	std::sort(sc.list.begin(), sc.list.end(),
		  [](const series &a, const series &b) {
			  return a.number != b.number ? a.number < b.number
						      : a.uid < b.uid;
		  });
	/* Names (see cb_dicom_list in cuboid.h). */
	std::vector<std::string> taken;
	for (series &s : sc.list) {
		std::string n;
		if (sc.list.size() == 1) {
			char b[128];
			cb_volume_display_name(dir, b, sizeof b);
			n = sanitise(b);
		} else {
			n = sanitise(s.description);
		}
		if (n.empty())
			n = s.number >= 0 ? "series-" + std::to_string(s.number)
					  : "series";
		std::string u = n;
		for (int k = 2;
		     std::find(taken.begin(), taken.end(), u) != taken.end();
		     k++)
			u = n + "-" + std::to_string(k);
		taken.push_back(u);
		s.name = u;
	}
	return CB_OK;
}

void fill(const series &s, cb_dicom_series *o)
{
	memset(o, 0, sizeof *o);
	snprintf(o->uid, sizeof o->uid, "%s", s.uid.c_str());
	snprintf(o->description, sizeof o->description, "%s",
		 s.description.c_str());
	o->number =
	    s.number >= INT_MIN && s.number <= INT_MAX ? (int)s.number : -1;
	o->files = (int)s.files.size();
	snprintf(o->name, sizeof o->name, "%s", s.name.c_str());
}

/* One slice's header and what every slice must share
 * (load_dicom_slices.c). */
typedef cb__dicom_slice slice;
typedef cb__dicom_geometry geometry;

/* Bytes of file f up to the end of its pixel data when that is stored
 * uncompressed (where its value starts, plus bytes), or 0 when it is not
 * (compressed, deflated; GDCM decides when it decodes it). GDCM itself reads a
 * file cut short in its pixel data without a word, the missing bytes as zeros.
 */
unsigned long long pixel_data_end(const std::string &f, size_t bytes)
{
	gdcm::Reader r;
	r.SetFileName(f.c_str());
	/* Pixel Data skipped: the stream stops at the start of its value. */
	const gdcm::Tag pd(0x7fe0, 0x0010);
	std::set<gdcm::Tag> skip;
	skip.insert(pd);
	if (!r.ReadUpToTag(pd, skip))
		return 0;
	const gdcm::TransferSyntax &t =
	    r.GetFile().GetHeader().GetDataSetTransferSyntax();
	if (t == gdcm::TransferSyntax::TS_END || t.IsEncapsulated() ||
	    t == gdcm::TransferSyntax::DeflatedExplicitVRLittleEndian)
		return 0;
	const size_t pos = r.GetStreamCurrentPosition();
	if (pos == (size_t)-1) /* no pixel data at all */
		return ULLONG_MAX;
	return (unsigned long long)pos + bytes;
}

/* The header of slice f into g (first) or checked against g
 * (cb__dicom_slice_check). */
int slice_header(const gdcm::Scanner &sc, const std::string &f, bool first,
		 geometry &g, slice &s, const char *dir, const char *file0,
		 cb_error *err)
{
	cb__dicom_header h;
	geometry &hg = h.g;
	hg.rows = integer(value(sc, f, ROWS), -1);
	hg.cols = integer(value(sc, f, COLS), -1);
	hg.bits = integer(value(sc, f, BITS_ALLOC), -1);
	hg.stored = integer(value(sc, f, BITS_STORED), hg.bits);
	hg.pixrep = integer(value(sc, f, PIX_REP), 0);
	h.spp = integer(value(sc, f, SPP), 1);
	h.frames = integer(value(sc, f, FRAMES), 1);
	h.iop_read = decimals(value(sc, f, IOP), hg.iop, 6);
	h.ipp_read = decimals(value(sc, f, IPP), s.ipp, 3);
	if (decimals(value(sc, f, PIX_SP), hg.pix, 2) != 2 ||
	    !(hg.pix[0] > 0 && hg.pix[1] > 0)) {
		hg.pix[0] = hg.pix[1] = 1.0; /* none: 1 mm, as GDCM does */
	}
	if (decimals(value(sc, f, SLOPE), &s.slope, 1) != 1 || s.slope == 0)
		s.slope = 1;
	if (decimals(value(sc, f, INTER), &s.inter, 1) != 1)
		s.inter = 0;
	s.file = f.c_str();
	return cb__dicom_slice_check(&h, first, &g, dir, base(f), file0, err);
}

/* Sorts the slices along n and checks their gaps (step 4,
 * cb__dicom_gaps); the spacing between slices into *step. thick: Slice
 * Thickness for a single slice. */
int stack(std::vector<slice> &sl, const double n[3], double thick, double *step,
	  const char *dir, cb_error *err)
{
	for (slice &s : sl)
		s.pos = n[0] * s.ipp[0] + n[1] * s.ipp[1] + n[2] * s.ipp[2];
	std::stable_sort(
	    sl.begin(), sl.end(),
	    [](const slice &a, const slice &b) { return a.pos < b.pos; });
	return cb__dicom_gaps(sl.data(), sl.size(), n, thick, step, dir, err);
}

/* Decodes slice s into dst (bytes long): GDCM's ImageReader. */
int decode(const slice &s, const geometry &g, void *dst, size_t bytes,
	   const char *dir, cb_error *err)
{
	gdcm::ImageReader r;
	r.SetFileName(s.file);
	if (!r.Read())
		return cb_error_set(err, CB_E_FORMAT,
				    "%s: %s: GDCM cannot read the image "
				    "(truncated or corrupt)",
				    dir, base(s.file));
	const gdcm::Image &im = r.GetImage();
	const gdcm::PixelFormat &pf = im.GetPixelFormat();
	if (im.GetDimension(0) != (unsigned)g.cols ||
	    im.GetDimension(1) != (unsigned)g.rows ||
	    pf.GetSamplesPerPixel() != 1 || pf.GetBitsAllocated() != g.bits)
		return cb_error_set(
		    err, CB_E_FORMAT,
		    "%s: %s: the image (%u x %u, %u bits) is "
		    "not what its header said (%ld x %ld, "
		    "%ld bits), or the file changed",
		    dir, base(s.file), im.GetDimension(0), im.GetDimension(1),
		    (unsigned)pf.GetBitsAllocated(), g.cols, g.rows, g.bits);
	if (im.GetBufferLength() != bytes)
		return cb_error_set(err, CB_E_FORMAT,
				    "%s: %s: pixel data of %lu bytes, %zu "
				    "expected",
				    dir, base(s.file), im.GetBufferLength(),
				    bytes);
	if (!im.GetBuffer((char *)dst))
		return cb_error_set(
		    err, CB_E_FORMAT,
		    "%s: %s: cannot decode the pixel data (%s): "
		    "truncated or corrupt",
		    dir, base(s.file),
		    gdcm::TransferSyntax::GetTSString(im.GetTransferSyntax()));
	cb__dicom_fix_bits(dst, bytes / (size_t)(g.bits / 8), g.bits, g.stored,
			   g.pixrep != 0);
	return CB_OK;
}

/* A series' slices and what they share (steps 3 and 4), before any voxel
 * is decoded. */
struct stackup {
	std::vector<slice> sl;
	geometry g = {};
	cb__stype stored = CB__U8, type = CB__U8;
	bool uniform = true;
	size_t pixels = 0, slice_bytes = 0;
};

/* Steps 3 and 4 for series se: its headers checked, its slices sorted
 * and stacked; the source (dims, spacing, type, scaling, affine, name,
 * Window Center/Width) into sh, everything but its bytes. */
int headers(const char *dir, const scan &sc, const series &se, shared *sh,
	    stackup &st, cb_error *err)
{
	const gdcm::Scanner &scn = sc.scanner;
	std::vector<slice> &sl = st.sl;
	geometry &g = st.g;
	sl.resize(se.files.size());
	const std::string file0 = base(se.files[0]);
	for (size_t i = 0; i < se.files.size(); i++) {
		int rc = slice_header(scn, se.files[i], i == 0, g, sl[i], dir,
				      file0.c_str(), err);
		if (rc)
			return rc;
	}
	if (sl.size() > CB_MAX_DIM)
		return cb_error_set(err, CB_E_TOO_LARGE,
				    "%s: %zu slices, over the limit %d", dir,
				    sl.size(), CB_MAX_DIM);
	st.stored = cb__dicom_stype(&g);
	st.uniform = true;
	for (const slice &s : sl)
		st.uniform = st.uniform && s.slope == sl[0].slope &&
			     s.inter == sl[0].inter;
	/* Slices scaled differently are converted to float32 values. */
	st.type = st.uniform ? st.stored : CB__F32;
	st.pixels = (size_t)g.rows * (size_t)g.cols;
	st.slice_bytes = st.pixels * cb__stype_size(st.stored);
	size_t bytes = 0;
	if (cb__mul(st.pixels * cb__stype_size(st.type), sl.size(), &bytes))
		return cb_error_set(err, CB_E_TOO_LARGE,
				    "%s: %ld x %ld x %zu overflows memory "
				    "sizes",
				    dir, g.cols, g.rows, sl.size());
	double r[3], c[3], n[3], step = 1;
	int rc = cb__dicom_directions(&g, r, c, n, dir, file0.c_str(), err);
	double thick = 0;
	if (!rc && decimals(value(scn, sl[0].file, THICK), &thick, 1) != 1)
		thick = 0;
	if (!rc)
		rc = stack(sl, n, thick, &step, dir, err);
	if (rc)
		return rc;
	cb__dicom_frame(sh, &g, r, c, n, step, sl[0].ipp, sl.size());
	snprintf(sh->name, sizeof sh->name, "%s", se.name.c_str());
	sh->type = (int)st.type;
	sh->slope = st.uniform ? sl[0].slope : 1;
	sh->inter = st.uniform ? sl[0].inter : 0;
	/* Window Center/Width (the first pair when several). */
	double wc, ww;
	const std::string f0 = sl[0].file;
	if (decimals(value(scn, f0, WIN_C), &wc, 1) == 1 &&
	    decimals(value(scn, f0, WIN_W), &ww, 1) == 1 && ww > 0) {
		sh->window_set = 1;
		sh->window_lo = wc - ww / 2;
		sh->window_hi = wc + ww / 2;
	}
	return CB_OK;
}

/* Decodes slice k of st into dst, converted to st.type (tmp: a slice of
 * stored samples when the slices are scaled differently). */
int decode_slice(const stackup &st, size_t k, void *dst,
		 std::vector<uint8_t> &tmp, shared *sh, const char *dir,
		 cb_error *err)
{
	current(sh, st.sl[k].file);
	if (st.uniform)
		return decode(st.sl[k], st.g, dst, st.slice_bytes, dir, err);
	tmp.resize(st.slice_bytes);
	int rc = decode(st.sl[k], st.g, tmp.data(), st.slice_bytes, dir, err);
	if (!rc)
		cb__dicom_rescale(tmp.data(), st.stored, st.pixels,
				  st.sl[k].slope, st.sl[k].inter,
				  static_cast<float *>(dst));
	return rc;
}

/* The whole series as a cb__source of one decoded slice at a time (for
 * cb__source_window: a slab's window is the whole series'). */
struct slice_rows {
	const stackup *st;
	shared *sh;
	const char *dir;
	std::vector<uint8_t> buf, tmp;
	long held; /* the slice in buf, or -1 */
};

int slice_rows_row(void *ctx, int y, int z, const void **samples, cb_error *err)
{
	slice_rows *s = static_cast<slice_rows *>(ctx);
	const size_t row = (size_t)s->st->g.cols * cb__stype_size(s->st->type);
	if (s->held != z) {
		s->held = -1;
		int rc = decode_slice(*s->st, (size_t)z, s->buf.data(), s->tmp,
				      s->sh, s->dir, err);
		if (rc)
			return rc;
		s->held = z;
	}
	*samples = s->buf.data() + (size_t)y * row;
	return CB_OK;
}

int decode_series(const char *dir, const scan &sc, const series &se,
		  const cb_load_options *opt, shared *sh, int memfd,
		  cb_error *err)
{
	stackup st;
	int rc = headers(dir, sc, se, sh, st, err);
	if (rc)
		return rc;
	const std::vector<slice> &sl = st.sl;
	const geometry &g = st.g;
	/* A slab (cb_load_options.slices_set): only the sorted slices that
	 * hold its storage slices, a contiguous range of them when storage
	 * z comes from the slice axis (flipped or not); every slice when it
	 * comes from an in-plane axis (each slice then holds a part of the
	 * slab: decoded whole, as a whole load). */
	int z0 = 0, z1 = (int)sl.size();
	cb__source src = cb__dicom_source(sh, dir, NULL);
	if (opt->slices_set &&
	    (rc = cb__source_slab_rows(&src, opt->slice_lo, opt->slice_hi, &z0,
				       &z1, err)))
		return rc;
	const size_t held = (size_t)(z1 - z0);
	const size_t out_slice = st.pixels * cb__stype_size(st.type);
	const size_t bytes = out_slice * held; /* within the whole: headers */
	const size_t budget = cb__max_bytes(opt);
	if (budget && bytes > budget)
		return cb_error_set(err, CB_E_TOO_LARGE,
				    "%s: %ld x %ld x %zu pixels of %ld bits "
				    "are %zu bytes, more than the %zu allowed",
				    dir, g.cols, g.rows, held, g.bits, bytes,
				    budget);
	/* Uncompressed pixel data must fit in its file: a header that claims
	 * more is truncated (or lying), and is refused before the buffer is
	 * allocated. Every slice, a slab's or not: every rank refuses the
	 * same series. */
	for (const slice &s : sl) {
		current(sh, s.file);
		const unsigned long long end =
		    pixel_data_end(s.file, st.slice_bytes);
		struct stat fst;
		if (stat(s.file, &fst) != 0)
			return cb_error_set(err, CB_E_IO, "%s: %s: %s", dir,
					    base(s.file), strerror(errno));
		if (end == ULLONG_MAX)
			return cb_error_set(err, CB_E_FORMAT,
					    "%s: %s: no pixel data", dir,
					    base(s.file));
		if ((unsigned long long)fst.st_size < end)
			return cb_error_set(
			    err, CB_E_FORMAT,
			    "%s: %s: truncated pixel data: %ld x %ld pixels "
			    "of %ld bits need %zu bytes, the file ends %llu "
			    "bytes short",
			    dir, base(s.file), g.cols, g.rows, g.bits,
			    st.slice_bytes,
			    end - (unsigned long long)fst.st_size);
	}
	/* A slab of part of the series without a window of its own (the
	 * caller's, Window Center/Width; uint8 needs none): the whole
	 * series' percentiles, every slice decoded once and dropped (one
	 * slice held), so that every slab of it maps its values alike. */
	if (held < sl.size() && !opt->window_set && !sh->window_set &&
	    st.type != CB__U8) {
		slice_rows rows;
		rows.st = &st;
		rows.sh = sh;
		rows.dir = dir;
		rows.buf.resize(out_slice);
		rows.held = -1;
		cb__source all = src;
		all.row = slice_rows_row;
		all.ctx = &rows;
		rc = cb__source_window(&all, NULL, &sh->window_lo,
				       &sh->window_hi, err);
		if (rc)
			return rc;
		sh->window_set = 1;
	}

	/* The voxels go to the memfd the loading process maps. */
	void *mem;
	if ((rc = cb__dicom_voxels_map(memfd, bytes, dir, &mem, err)))
		return rc;
	uint8_t *buf = static_cast<uint8_t *>(mem);
	std::vector<uint8_t> tmp;
	for (int k = z0; !rc && k < z1; k++)
		rc = decode_slice(st, (size_t)k,
				  buf + (size_t)(k - z0) * out_slice, tmp, sh,
				  dir, err);
	cb__dicom_voxels_unmap(mem, bytes);
	current(sh, "");
	if (rc)
		return rc;
	sh->z0 = z0;
	sh->z1 = z1;
	sh->bytes = bytes;
	return CB_OK;
}

/* The series to load: the one of the directory (uid NULL) or uid's. */
int pick(const char *dir, const scan &sc, const char *uid, const series **se,
	 cb_error *err)
{
	*se = NULL;
	if (!uid) {
		if (sc.list.size() > 1) {
			std::string l;
			for (size_t i = 0; i < sc.list.size() && i < 4; i++)
				l += (i ? ", " : "") + sc.list[i].name;
			return cb_error_set(
			    err, CB_E_INVALID,
			    "%s: %zu DICOM series (%s%s); name one", dir,
			    sc.list.size(), l.c_str(),
			    sc.list.size() > 4 ? ", ..." : "");
		}
		*se = &sc.list[0];
		return CB_OK;
	}
	for (const series &s : sc.list)
		if (s.uid == uid)
			*se = &s;
	if (!*se)
		return cb_error_set(err, CB_E_INVALID, "%s: no DICOM series %s",
				    dir, uid);
	return CB_OK;
}

/* Runs f, turning a C++ exception into an error. */
template <typename F> int guarded(const char *dir, cb_error *err, F f)
{
	try {
		return f();
	} catch (const std::bad_alloc &) {
		return cb_error_set(err, CB_E_NOMEM,
				    "%s: out of memory reading DICOM", dir);
	} catch (const std::exception &e) {
		return cb_error_set(err, CB_E_FORMAT, "%s: GDCM: %s", dir,
				    e.what());
	} catch (...) {
		return cb_error_set(err, CB_E_FORMAT,
				    "%s: GDCM failed on a file", dir);
	}
}

/* cb__dicom_work running work (a lambda of (sh, memfd)) with every C++
 * exception turned into an error in sh->err: none may reach the C frames
 * of load_dicom_child.c. */
template <typename F> struct reader_work {
	const char *dir;
	F *work;
	static int run(void *ctx, shared *sh, int memfd)
	{
		const reader_work *k = static_cast<const reader_work *>(ctx);
		return guarded(k->dir, &sh->err,
			       [&]() { return (*k->work)(sh, memfd); });
	}
};

/* Runs work in the reader process (cb__dicom_isolated). */
template <typename F>
int isolated(const char *dir, shared *sh, int keep_fd, cb_error *err, F work)
{
	reader_work<F> c = {dir, &work};
	return cb__dicom_isolated(dir, sh, keep_fd, reader_work<F>::run, &c,
				  err);
}

} /* namespace */

extern "C" int cb_dicom_list(const char *dir, cb_dicom_series *out, int max,
			     int *count, cb_error *err)
{
	if (count)
		*count = 0;
	if (!dir || !*dir)
		return cb_error_set(err, CB_E_INVALID, "no directory given");
	if (!out || max < 0)
		max = 0;
	const size_t bytes = SHARED_LIST + (size_t)max * sizeof *out;
	shared *sh = cb__dicom_shared_map(bytes);
	if (!sh)
		return cb_error_set(err, CB_E_NOMEM, "%s: out of memory", dir);
	cb_dicom_series *list = reinterpret_cast<cb_dicom_series *>(
	    reinterpret_cast<char *>(sh) + SHARED_LIST);
	int rc = isolated(dir, sh, -1, err, [&](shared *, int) {
		scan sc;
		int r = scan_dir(dir, sc, sh, &sh->err);
		if (r)
			return r;
		for (size_t i = 0; i < sc.list.size() && (int)i < max; i++)
			fill(sc.list[i], &list[i]);
		sh->count = (int)std::min(sc.list.size(), (size_t)INT_MAX);
		return (int)CB_OK;
	});
	if (!rc) {
		for (int i = 0; i < sh->count && i < max; i++)
			out[i] = list[i];
		if (count)
			*count = sh->count;
	}
	cb__dicom_shared_unmap(sh, bytes);
	return rc;
}

extern "C" int cb_dicom_load(const char *dir, const char *uid, const char *name,
			     const cb_load_options *opt, cb_volume **out,
			     cb_error *err)
{
	if (!out)
		return cb_error_set(err, CB_E_INVALID, "no output volume");
	*out = NULL;
	if (opt && opt->decoded_bytes)
		*opt->decoded_bytes = 0;
	if (!dir || !*dir)
		return cb_error_set(err, CB_E_INVALID, "no directory given");
	cb_load_options o;
	if (opt)
		o = *opt;
	else
		cb_load_options_default(&o);
	auto work = [&](shared *sh, int memfd) {
		scan sc;
		int r = scan_dir(dir, sc, sh, &sh->err);
		const series *se = NULL;
		if (!r)
			r = pick(dir, sc, uid, &se, &sh->err);
		if (r)
			return r;
		return decode_series(dir, sc, *se, &o, sh, memfd, &sh->err);
	};
	reader_work<decltype(work)> c = {dir, &work};
	return cb__dicom_load_child(dir, name, &o,
				    opt ? opt->decoded_bytes : NULL, c.run, &c,
				    out, err);
}

extern "C" int cb__dicom_probe(const char *dir, const cb_load_options *opt,
			       int dims[3], cb_error *err)
{
	(void)opt; /* the budget is checked on the slab a load decodes */
	shared *sh = cb__dicom_shared_map(sizeof(shared));
	if (!sh)
		return cb_error_set(err, CB_E_NOMEM, "%s: out of memory", dir);
	int rc = isolated(dir, sh, -1, err, [&](shared *, int) {
		scan sc;
		int r = scan_dir(dir, sc, sh, &sh->err);
		const series *se = NULL;
		if (!r)
			r = pick(dir, sc, NULL, &se, &sh->err);
		stackup st;
		if (!r)
			r = headers(dir, sc, *se, sh, st, &sh->err);
		return r;
	});
	if (!rc) {
		cb__source src = cb__dicom_source(sh, dir, NULL);
		rc = cb__source_dims(&src, dims, err);
	}
	cb__dicom_shared_unmap(sh, sizeof(shared));
	return rc;
}
