/*
 * cuboid.h - public API of libcuboid, the cuboid-order volume renderer.
 *
 * Data flows one way:
 *   file -> loader -> cb_volume (aligned, padded, per-brick ranges)
 *        -> cb_render_params (camera + transfer function + traversal)
 *        -> cb_render() -> RGB image -> cb_png_encode() -> bytes.
 *
 * The library has no threads and no global state. Parallelism is injected
 * through cb_parallel_for; memory can be injected through cb_allocator (the
 * tests use it to make the Nth allocation fail). Every fallible function
 * returns 0 on success or a negative CB_E* code, and fills the optional
 * cb_error with a message that names the input and the problem.
 */
#ifndef CUBOID_H
#define CUBOID_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* ---- errors ---------------------------------------------------------- */

enum {
	CB_OK = 0,
	CB_E_INVALID = -1,  /* bad argument, spec, header or parameter */
	CB_E_NOMEM = -2,    /* allocation failed or over the memory budget */
	CB_E_IO = -3,	    /* cannot open/read/write a file */
	CB_E_FORMAT = -4,   /* file content is malformed or truncated */
	CB_E_TOO_LARGE = -5 /* dimensions overflow or exceed a limit */
};

typedef struct cb_error {
	int code;
	char message[512];
} cb_error;

/* Sets err (if not NULL) to code and a printf-style message; returns code. */
int cb_error_set(cb_error *err, int code, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

/* ---- memory ---------------------------------------------------------- */

/* An injectable allocator. alloc returns memory aligned to `align` (a power
 * of two, at least sizeof(void*)) or NULL. Passing NULL wherever a
 * cb_allocator is taken means the system allocator. */
typedef struct cb_allocator {
	void *(*alloc)(void *ctx, size_t size, size_t align);
	void (*free)(void *ctx, void *ptr);
	void *ctx;
} cb_allocator;

/* Allocates through a (or the system allocator when a is NULL). */
void *cb_alloc(const cb_allocator *a, size_t size, size_t align);
/* Frees memory from cb_alloc with the same allocator; ptr may be NULL. */
void cb_free(const cb_allocator *a, void *ptr);

/* ---- volumes --------------------------------------------------------- */

typedef enum cb_type {
	CB_TYPE_UINT8,
	CB_TYPE_INT8,
	CB_TYPE_UINT16,
	CB_TYPE_INT16,
	CB_TYPE_FLOAT32
} cb_type;

/* Name of a type as in the Open SciVis raw naming ("uint8", ...). */
const char *cb_type_name(cb_type t);

/* The paper's cuboid: 128 voxels along x (the contiguous axis) by 8 by 8:
 * 8 KiB, a quarter of a 32 KiB L1 data cache (--paper's fixed shape, and
 * the shape the storage pitches spread over the L1 sets). */
#define CB_DEFAULT_CUBOID_X 128
#define CB_DEFAULT_CUBOID_Y 8
#define CB_DEFAULT_CUBOID_Z 8
/* Default voxels per cuboid when its shape follows the view direction:
 * the share of the L3 a guest of the machine measured here can count on
 * (8 MiB at one byte a voxel), not L2: a vector visit's fixed cost is
 * amortised over 4-16 times the samples of an L2-sized cuboid, and the
 * L2 already holds a task tile's rays through it (docs/BENCHMARKS.md,
 * section 10, has the budgets side by side). */
#define CB_DEFAULT_CUBOID_BUDGET 8388608

/* Side of the bricks of the value-range grid (a power of two): the
 * sample loops jump over empty bricks (empty-space skipping), so small
 * bricks fit the empty space around and inside objects closely; a frame's
 * cuboids, whatever their shape, are culled when all their bricks are
 * empty. */
#define CB_BRICK_SHIFT 3
#define CB_BRICK (1 << CB_BRICK_SHIFT)

/* Value range of one brick: `lo..hi` over its own voxels (what
 * nearest sampling can see) and `lo_halo..hi_halo` including a one-voxel border
 * (what trilinear sampling can see). */
typedef struct cb_range {
	uint8_t lo, hi, lo_halo, hi_halo;
} cb_range;

/*
 * A volume of one byte per voxel, x fastest. Read-only after
 * cb_volume_finish(): any number of threads may render it at once.
 *
 * Storage is padded: every row and slice starts on a 64-byte boundary,
 * the row and slice pitches are chosen so that the cache lines of one
 * cuboid spread over all L1 sets, and a one-voxel border that replicates
 * the edge voxels surrounds the data (so trilinear sampling needs no
 * clamping). Use cb_volume_voxel() or cb_volume_row(); never assume
 * pitch_y == dims[0].
 */
typedef struct cb_volume {
	int dims[3];	   /* voxels along x, y, z */
	double spacing[3]; /* world units per voxel along x, y, z */
	size_t pitch_y;	   /* bytes from (x,y,z) to (x,y+1,z) */
	size_t pitch_z;	   /* bytes from (x,y,z) to (x,y,z+1) */
	uint8_t *origin;   /* voxel (0,0,0) */

	int nbricks[3]; /* bricks of CB_BRICK^3 voxels along each axis */
	cb_range *brick_ranges;	    /* per brick, x fastest */
	uint8_t value_lo, value_hi; /* the smallest and largest voxel
				       (cb_volume_finish) */
	/* histogram[k]: how many voxels hold the value k (the border not
	 * counted), so the counts sum to dims[0] * dims[1] * dims[2]. Filled
	 * by cb_volume_finish, once per volume, for what shows the data
	 * (a transfer-function editor) to read without a pass of its own;
	 * window_lo..window_hi below says what file values k stands for. */
	uint64_t histogram[256];

	/* Where the data came from. */
	char name[128];	     /* display name (file name without extensions) */
	char source[512];    /* file path or phantom spec */
	cb_type source_type; /* type in the file */
	double window_lo;    /* source value mapped to 0 */
	double window_hi;    /* source value mapped to 255; in between the
				map is linear (value k stands for window_lo
				+ k / 255 (window_hi - window_lo)) and
				values outside clamp to 0 or 255; equal
				ends are a threshold (above: 255, else 0) */

	/* Where the voxels lie in the world (docs/SERVER.md, "World
	 * coordinates"): RAS+ millimetres, +x toward the patient's right,
	 * +y anterior, +z superior. The centre of voxel (i, j, k) is at
	 * affine * (i, j, k, 1); the columns of the upper 3 x 3 have the
	 * lengths spacing[0..2]. Loaders reorder the voxels (axis
	 * permutations and flips only, exact) to the storage order closest
	 * to LPS (+i toward the patient's left, +j posterior, +k superior),
	 * so what is left in the affine is a rotation near the identity
	 * times diag(-1, -1, 1), exactly that for an axis-aligned file; the
	 * camera maps world rays into voxel space through it. Volumes
	 * without orientation (raw files, phantoms, NIfTI without qform
	 * or sform, NRRD without space directions) are taken as LPS as
	 * stored: affine diag(-sx, -sy, sz), origin 0
	 * (cb_volume_create's default). */
	double affine[4][4];
	char axes[4];		  /* the storage axes' directions, one of RLAPSI
				     each: "LPS" for an axis-aligned volume */
	char file_axes[4];	  /* the same for the file's own axis order */
	char orientation_from[8]; /* "sform", "qform", "space" (NRRD),
				     "dicom" or "none" (LPS assumed) */

	/* The slices held: [slice_lo, slice_hi) of z, the border slices -1
	 * and dims[2] included. A whole volume holds [-1, dims[2] + 1); a
	 * slab volume (slab = 1: cb_volume_keep_slices, or
	 * cb_load_options.slices_set) fewer, and only cb_render_slab
	 * renders it; its value range and histogram are those of the
	 * slices held (cb_render_slab's caller sets value_lo and value_hi
	 * to the whole volume's), its brick ranges zero. */
	int slab;
	int slice_lo, slice_hi;

	/* Private: the allocation behind origin. */
	void *storage_;
	size_t storage_bytes_;	   /* slab: of the slices held */
	size_t storage_map_bytes_; /* slab: the mapping (volume.c) */
	int storage_hugepage_;
	cb_allocator alloc_;
	int has_alloc_;
} cb_volume;

/* Largest dimension accepted along any axis. */
#define CB_MAX_DIM 16384

/* Largest ratio of the largest to the smallest voxel spacing. Rays step by
 * the smallest spacing, so a ray along the coarse axis takes this many
 * samples per voxel: the bound keeps one frame's cost within a small
 * multiple of an isotropic volume's (real scans stay under about 20). */
#define CB_MAX_SPACING_RATIO 100.0

/*
 * Creates an empty (all zero) volume of dims voxels with the given spacing
 * (NULL = 1,1,1).
 * max_bytes limits the storage (0 = no limit beyond overflow checks).
 * On success *out owns the volume; fill it with cb_volume_row(), then call
 * cb_volume_finish(). Fails with CB_E_TOO_LARGE on overflow or over budget,
 * CB_E_INVALID on a spacing that is not positive and finite or whose
 * largest/smallest ratio exceeds CB_MAX_SPACING_RATIO.
 */
int cb_volume_create(cb_volume **out, const int dims[3],
		     const double spacing[3], size_t max_bytes,
		     const cb_allocator *alloc, cb_error *err);

/* Writable pointer to the nx voxels of row (y, z); valid until finish.
 * y and z may be -1 (the border): the offsets are signed. */
static inline uint8_t *cb_volume_row(cb_volume *v, int y, int z)
{
	return v->origin + (ptrdiff_t)y * (ptrdiff_t)v->pitch_y +
	       (ptrdiff_t)z * (ptrdiff_t)v->pitch_z;
}

/* Voxel (x, y, z); x, y, z may be -1 or dims (the replicated border). */
static inline uint8_t cb_volume_voxel(const cb_volume *v, int x, int y, int z)
{
	return v->origin[(ptrdiff_t)x + (ptrdiff_t)y * (ptrdiff_t)v->pitch_y +
			 (ptrdiff_t)z * (ptrdiff_t)v->pitch_z];
}

/* Fills the replicated border and computes the per-brick ranges, the
 * value range and the histogram. Call once after the data is written;
 * the volume is read-only after. */
int cb_volume_finish(cb_volume *v, cb_error *err);

/* cb_volume_finish with the brick ranges and the histogram computed as
 * tasks of pf (one per layer of bricks; NULL: serially). The result is
 * the same whatever the threads: integer counts and extrema. */
struct cb_parallel_for;
int cb_volume_finish_on(cb_volume *v, const struct cb_parallel_for *pf,
			cb_error *err);

/* Keeps only the slices [slice_lo, slice_hi) of v (clamped to [-1,
 * dims[2] + 1), the border slices counted; they must be held) and frees
 * the others' storage: v becomes a slab volume (cb_volume.slab). Voxel
 * bytes and pitches are unchanged. CB_E_INVALID for slices not held,
 * CB_E_NOMEM (v unchanged) without memory. */
int cb_volume_keep_slices(cb_volume *v, int slice_lo, int slice_hi,
			  cb_error *err);

/* Bytes of memory the volume holds (storage and metadata). */
size_t cb_volume_resident_bytes(const cb_volume *v);

/* Frees a volume (NULL is allowed). */
void cb_volume_free(cb_volume *v);

/* ---- loading --------------------------------------------------------- */

typedef struct cb_load_options {
	/* Window for non-uint8 sources: source values lo..hi map to 0..255.
	 * When window_set is 0 the window is the 0.5-99.5 percentile range. */
	int window_set;
	double window_lo, window_hi;
	size_t max_bytes;	   /* volume storage budget, 0 = default */
	const cb_allocator *alloc; /* NULL = system allocator */
	/* Threads for the load's passes over the voxels (the summaries of
	 * cb_volume_finish_on); NULL = the loading thread alone. */
	const struct cb_parallel_for *parallel;

	/* slices_set: load a slab volume of the slices [slice_lo,
	 * slice_hi) (cb_volume_keep_slices; z after the reordering to
	 * LPS), the same bytes as the whole volume cut. A raw file reads
	 * only those slices (a non-uint8 one reads the whole file once
	 * more for its window); NIfTI and NRRD (raw and gzip encodings)
	 * stream the file, never holding more than the slab and a few
	 * rows (a non-uint8 one without a window reads every row once
	 * more for its window, twice more for 32-bit and float data; a
	 * gzip file is inflated to its end to check it); a DICOM series
	 * decodes only the slices that hold the slab when storage z comes
	 * from its slice axis (flipped or not), every slice when it comes
	 * from an in-plane axis or the slab holds only a border slice;
	 * without Window Center/Width or a window given, a non-uint8
	 * series is decoded once more (twice for 32-bit and float data),
	 * slice by slice, for the whole series' window. Other NRRD encodings
	 * and phantoms are loaded whole, then cut. */
	int slices_set;
	int slice_lo, slice_hi;
	/* NULL, or where a DICOM load writes the bytes of decoded voxels it
	 * held outside alloc (the reader's shared buffer: a slab's slices
	 * alone when slices_set, but every slice in the two cases above),
	 * 0 when it failed: what the memory bound of a slab load is
	 * checked against. Other formats leave it. */
	size_t *decoded_bytes;
} cb_load_options;

/* Sets the defaults described above. */
void cb_load_options_default(cb_load_options *o);

/*
 * Loads a volume from `spec`: a raw file named name_XxYxZ_type.raw (with
 * an optional name.json sidecar giving "spacing"), a NIfTI-1 .nii or
 * .nii.gz, an NRRD .nrrd or .nhdr, a directory of one DICOM series
 * (cb_dicom_load), or a phantom "phantom:shells:N" or
 * "phantom:ml:N". opt may be NULL. On error *out is NULL, nothing leaks,
 * and err names the file and the problem.
 */
int cb_volume_load(const char *spec, const cb_load_options *opt,
		   cb_volume **out, cb_error *err);

/*
 * The dims cb_volume_load(spec, opt) would give (z after the reordering
 * to LPS), from the header alone (a raw file's name): what a process
 * needs to pick its slab before loading it (cb_slab_bounds, then
 * cb_load_options.slices_set). Checks what a NIfTI or NRRD header says
 * (dimensions, type, budget, orientation; a raw file: its name), not the
 * voxels. A DICOM directory: its one series' headers (what a load checks
 * of sizes, formats, orientations and slice gaps; the budget is checked
 * by the load, on what it decodes). CB_E_INVALID for a phantom (known by
 * making it), or a load's errors.
 */
int cb_volume_probe(const char *spec, const cb_load_options *opt, int dims[3],
		    cb_error *err);

/* ---- DICOM ----------------------------------------------------------- */

/* One series of a DICOM directory (cb_dicom_list). */
typedef struct cb_dicom_series {
	char uid[65];	      /* Series Instance UID */
	char description[65]; /* Series Description ("" when missing) */
	int number;	      /* Series Number, -1 when missing */
	int files;	      /* image files (slices) */
	char name[128];	      /* volume name (see cb_dicom_list) */
} cb_dicom_series;

/* Most files one DICOM directory may hold (its subdirectories, to a depth
 * of 8, included): a bound on the scan, not on real series. */
#define CB_DICOM_MAX_FILES 100000

/*
 * Lists the DICOM image series under directory dir (read with GDCM;
 * subdirectories and a DICOMDIR's tree included, other files skipped),
 * ordered by Series Number, then UID. Each series' name: the directory's
 * base name when it holds one series; else its Series Description, or
 * "series-N" (Series Number) when that is missing, made a volume name
 * (letters, digits, '.', '-', '_'; other characters as '_'), a name
 * already taken getting "-2", "-3", .... Writes at most max series to
 * out and their total to *count. CB_E_IO when dir cannot be read,
 * CB_E_INVALID when it holds no DICOM image (not a volume, like a file
 * of unknown extension), CB_E_TOO_LARGE past CB_DICOM_MAX_FILES files.
 */
int cb_dicom_list(const char *dir, cb_dicom_series *out, int max, int *count,
		  cb_error *err);

/*
 * Loads the series uid of directory dir (NULL: the only series, refused
 * when dir holds several) as a volume named name (NULL: the series' name
 * from cb_dicom_list). Slices are sorted by position along the slice
 * normal (docs/SERVER.md, "DICOM"); uneven gaps, mixed sizes,
 * orientations or pixel formats, truncated pixel data and sizes past the
 * budget are refused, each with a message that names the file. The
 * source values are Rescale Slope/Intercept applied (Hounsfield units
 * for a CT); the window, unless opt sets one, is Window Center/Width
 * when present. cb_volume_load(dir) is cb_dicom_load(dir, NULL, NULL).
 * GDCM runs in a child process (this and cb_dicom_list fork): a file that
 * crashes it is refused with CB_E_FORMAT, naming the file; the voxels it
 * decodes are not from opt's allocator (the volume is). With
 * opt->slices_set it gives a slab volume, decoding only the slices that
 * hold it (cb_load_options.slices_set).
 */
int cb_dicom_load(const char *dir, const char *uid, const char *name,
		  const cb_load_options *opt, cb_volume **out, cb_error *err);

/* Generates a phantom ("shells" or "ml") of n^3 voxels. */
int cb_phantom_create(const char *kind, int n, const cb_load_options *opt,
		      cb_volume **out, cb_error *err);

/* Parsed Open SciVis raw file name: name_XxYxZ_type.raw. */
typedef struct cb_raw_name {
	char name[128];
	int dims[3];
	cb_type type;
} cb_raw_name;

/* Parses the file name part of path; CB_E_INVALID if it does not match. */
int cb_raw_name_parse(const char *path, cb_raw_name *out, cb_error *err);

/* Display name of a volume file: its base name without extensions and,
 * for raw files, without the _XxYxZ_type part; every byte that is not
 * part of printable UTF-8 (control characters, broken or overlong
 * sequences) becomes '_', so the name is safe in JSON, logs and headers.
 * Writes at most size bytes. */
void cb_volume_display_name(const char *path, char *out, size_t size);

/* ---- transfer functions ---------------------------------------------- */

#define CB_TF_MAX_POINTS 64

/* A piecewise-linear map from voxel value (0..255) to colour and opacity.
 * Control points are sorted by value; below the first and above the last
 * the end points' colours hold. */
typedef struct cb_tf_point {
	float value;	  /* 0..255 */
	float r, g, b, a; /* 0..1 */
} cb_tf_point;

typedef struct cb_tf {
	char name[32]; /* preset name, or "custom" */
	int count;
	cb_tf_point points[CB_TF_MAX_POINTS];
} cb_tf;

/* Number of presets, and preset i's name (NULL when out of range). */
int cb_tf_preset_count(void);
const char *cb_tf_preset_name(int index);

/*
 * Parses a preset name ("grey", "ct-bone", "ct-soft", "mri", ...) or a
 * custom spec "V:R,G,B,A;V:R,G,B,A;..." with V in 0..255 strictly
 * increasing and R,G,B,A finite in 0..1. err says what is wrong.
 */
int cb_tf_parse(const char *spec, cb_tf *out, cb_error *err);

/*
 * Writes tf's points as a custom spec, each number the shortest decimal
 * that cb_tf_parse reads back to the same float: parsing the text gives
 * the same points. Returns the length, or -1 when buf is too small or a
 * point holds a number no spec can give (a TF from cb_tf_parse never does).
 */
int cb_tf_format(const cb_tf *tf, char *buf, size_t len);

/* Evaluates the TF at value v (any float; clamped to the end points). */
void cb_tf_eval(const cb_tf *tf, float v, float rgba[4]);

/*
 * Window/level, as in a medical viewer: out is tf with its value axis
 * 0..255 laid over [level - width / 2, level + width / 2] (width > 0), so
 * the TF's whole shape shows within the window and its end points' colours
 * hold beyond it. Point values may leave 0..255 (cb_tf_eval takes any);
 * points the mapping would merge (a narrow window) keep the later one.
 */
void cb_tf_window(const cb_tf *tf, double level, double width, cb_tf *out);

/* ---- rendering ------------------------------------------------------- */

typedef enum cb_algo {
	CB_ALGO_PIXEL, /* scanline pixel order: the paper's baseline */
	CB_ALGO_TILED, /* pixel order over small square screen tiles */
	CB_ALGO_CUBOID /* cuboid order (Nukata et al. 2003) */
} cb_algo;

typedef enum cb_interp { CB_INTERP_NEAREST, CB_INTERP_LINEAR } cb_interp;

typedef enum cb_compositing {
	CB_BACK_TO_FRONT, /* the paper's c = c * t + ca, far end first */
	CB_FRONT_TO_BACK  /* c += T * ca, T *= t, from the eye outward, with
			     early ray termination */
} cb_compositing;

/* What a ray makes of its samples (docs/DESIGN.md, "Blend modes"). Every
 * mode but composite takes the sample's value (the table index: the voxel
 * with nearest sampling, the quarter value with trilinear), reduces the
 * ray's values to one, and shows the transfer function's colour times
 * its opacity at that value (no opacity correction: one value per ray),
 * over black; a ray with no sample is black. */
typedef enum cb_blend {
	CB_BLEND_COMPOSITE, /* emission and absorption (compositing) */
	CB_BLEND_MIP,	    /* the largest value on the ray */
	CB_BLEND_MINIP,	    /* the smallest */
	CB_BLEND_AVERAGE,   /* the mean of the ray's values (the colour
			       between the table's entries either side) */
	CB_BLEND_ISO	    /* the first crossing of the value iso, refined
			       between samples: the TF's colour there, lit
			       by the shading (docs/DESIGN.md, "Blend
			       modes") */
} cb_blend;

/* Name <-> value ("pixel", "tiled", "cuboid"; "nearest", "linear"): the
 * value lists of the parameter table's rows; an unknown value is "?". */
const char *cb_algo_name(cb_algo a);
int cb_algo_parse(const char *s, cb_algo *out);
const char *cb_interp_name(cb_interp i);
int cb_interp_parse(const char *s, cb_interp *out);
/* "back-to-front", "front-to-back". */
const char *cb_compositing_name(cb_compositing c);
int cb_compositing_parse(const char *s, cb_compositing *out);
/* "composite", "mip", "minip", "average" (requests set the mode through
 * the parameter table: cb_render_params_set). */
const char *cb_blend_name(cb_blend b);

/* The sample loop that marches the rays. Every loop gives the same bytes:
 * each ray performs the same float operations in any of them. */
typedef enum cb_isa {
	CB_ISA_AUTO,   /* the fastest this CPU runs (docs/DESIGN.md) */
	CB_ISA_SCALAR, /* one ray at a time (the paper's loop) */
	CB_ISA_AVX2,   /* 8 rays per iteration */
	CB_ISA_AVX512  /* 16 rays per iteration (AVX-512F/BW/DQ/VL) */
} cb_isa;

/* "auto", "scalar", "avx2", "avx512". */
const char *cb_isa_name(cb_isa i);
int cb_isa_parse(const char *s, cb_isa *out);
/* Whether this CPU runs isa's loop (auto and scalar: always). */
int cb_isa_available(cb_isa isa);

/*
 * Orbit camera around the volume centre, in world units (millimetres of
 * the volume's affine, RAS+). Superior (+z) is up. Azimuth turns about
 * the superior axis: 0 = the anterior view (the camera in front of the
 * face, looking posterior, the patient's left on the image's right), 90
 * = the camera on the patient's left, 180 = posterior, 270 = right;
 * elevation lifts toward superior (90 = looking down from above). In the
 * storage axes of an axis-aligned volume (LPS) that is: az 0 = camera on
 * the -y side, 90 = on the +x side.
 * Any values are allowed; beyond +-90 the camera goes over the pole.
 * distance is in bounding-sphere radii from the centre; 0 selects the fit
 * distance at which the sphere just fills the shorter image side
 * (VTK's ResetCamera convention). Below 1 the camera may be inside the
 * volume: only what lies in front of it is rendered. In orthographic mode
 * the sphere fills the shorter side at the fit distance and the view scales
 * with distance / fit distance.
 */
typedef struct cb_camera {
	double azimuth_deg;
	double elevation_deg;
	double distance; /* radii, 0 = fit */
	double fov_deg;	 /* vertical field of view, perspective only */
	int orthographic;
	int width, height;
} cb_camera;

/* Injected parallel-for: run(self, n, fn, ctx) calls fn(ctx, i) for every
 * i in 0..n-1, in any order on any threads, and returns when all are done.
 * A NULL cb_parallel_for (or NULL run) runs the tasks serially. To cancel a
 * frame, run may skip tasks: cb_render then still returns safely (no crash,
 * no leak), but the image is undefined and must be thrown away. */
typedef void (*cb_task_fn)(void *ctx, int index);
typedef struct cb_parallel_for {
	void (*run)(void *self, int n, cb_task_fn fn, void *ctx);
	void *self;
} cb_parallel_for;

/* Most clip planes a frame takes. */
#define CB_MAX_CLIP_PLANES 6

/* Clip planes: a sample at p (voxel coordinates: voxel i spans [i, i+1)
 * along each axis) is kept iff a x + b y + c z + d >= 0 for every plane
 * (a, b, c, d) = plane[k], k < count. */
/*
 * Gradient shading (docs/DESIGN.md, "Shading"): Blinn-Phong with one white
 * directional light, two-sided. A composited sample of premultiplied colour
 * (a r, a g, a b) and opacity a becomes
 *     a rgb * (ambient + diffuse |n.l|) + specular |n.h|^shininess * a
 * with n the unit gradient in world units (central differences per voxel,
 * interpolated as the value is), l the light, h the half vector of l and
 * the view direction. A zero gradient gives ambient only. Applies to
 * blend=composite; the one-value blend modes are not shaded.
 */
typedef struct cb_shading {
	int on;
	double light_az, light_el; /* the light's direction from the camera
				      (0, 0: a headlight), degrees: az
				      toward the image's right, el toward
				      its top */
	double ambient, diffuse, specular; /* VTK's 0.1, 0.7, 0.2 */
	int shininess;			   /* the specular power (10) */
} cb_shading;

typedef struct cb_clip {
	int count;
	double plane[CB_MAX_CLIP_PLANES][4];
} cb_clip;

typedef struct cb_render_params {
	cb_camera camera;
	const cb_tf *tf; /* NULL = the "grey" preset */
	cb_algo algo;
	cb_interp interp;
	cb_compositing compositing;
	cb_blend blend;		   /* composite (default), or one value per
				      ray: mip, minip, average, iso */
	double iso;		   /* blend=iso: the surface's value, 0..255 */
	double wl_level, wl_width; /* window/level: the TF's value axis
				      0..255 laid over the 8-bit values
				      [level - width / 2, level + width / 2]
				      (cb_tf_window); width 0: none */
	int crop[6];		   /* samples only in [crop[0], crop[1]) x
				      [crop[2], crop[3]) x [crop[4], crop[5])
				      (voxel coordinates, whole voxels;
				      clamped to the volume); all 0: none */
	cb_clip clip;		   /* and only on the kept side of each of
				      these planes; count 0: none */
	cb_shading shading;	   /* gradient shading of composited
				      samples (off by default) */
	/* Gradient opacity (docs/DESIGN.md, "Gradient opacity"), as
	 * Slicer's: with hi > 0, blend=composite samples keep the fraction
	 * clamp((|grad v| - lo) / (hi - lo), 0, 1) of their opacity, |grad
	 * v| the gradient's length in 8-bit values per world unit (the
	 * shading's gradient, halved: central differences span two voxels),
	 * so flat regions fade and boundaries stay; hi must exceed lo. hi 0:
	 * off (default). */
	double grad_opacity_lo, grad_opacity_hi;
	double termination;	   /* front to back: a ray stops once its
				      opacity reaches this (0.99); 1 = never */
	double sample_distance;	   /* in units of the smallest spacing, > 0 */
	int cuboid[3];		   /* cuboid size; all 0 = chosen per frame
				      (see cuboid_budget) */
	int cuboid_budget;	   /* voxels per cuboid when the shape is
				      chosen per frame from the view direction
				      (long along the rays); 0 = the paper's
				      fixed 128 x 8 x 8 */
	int tile;		   /* tiled pixel order: tile side (8) */
	int task_tile;		   /* side of the screen tiles handed to the
				      parallel-for (64) */
	int skip;		   /* empty-space skipping: 1 on, 0 off,
				      CB_SKIP_AUTO (default) per frame where
				      it pays; samples in bricks the TF makes
				      fully transparent are jumped over; the
				      image is unchanged */
	const cb_allocator *alloc; /* per-frame scratch, NULL = system */
	int count_lanes;	   /* a diagnostic, not a picture parameter: 1
				      makes cuboid order's vector loops count
				      the samples their lanes composite
				      (cb_render_stats.lane_samples), which
				      costs a little time; benchmarks count
				      in untimed frames */
	int offset_window;	   /* a diagnostic: > 0 makes cuboid order's
				      AVX-512 visits count voxel offsets from
				      each cuboid (x, y from its corner, z
				      from its middle), for samples within
				      this many slices of it (at most what
				      fits 32 bits), as they do by
				      themselves for volumes of 2 GiB or more
				      (tests use it on small volumes) */
	cb_isa isa; /* sample loop (auto); CB_ISA_SCALAR is the paper's
		       one ray at a time; one the CPU lacks is
		       CB_E_INVALID */
} cb_render_params;

/* Sets every field to its default from the parameter table (src/params.c,
 * the column "default" of GET /params): az 0, el 0, fit distance, fov 30,
 * perspective, 512 x 512, grey (tf NULL), cuboid order, nearest, front to
 * back with termination at opacity 0.99, sample distance 1, the
 * view-dependent cuboid shape, tiles 8 and 64, skipping where it pays, the
 * fastest loop; alloc NULL. cb_render_params_paper() gives the published
 * algorithm. */
void cb_render_params_default(cb_render_params *p);

/* The paper's published loop on top of p (the table's preset "paper"):
 * back to front, no termination, fixed 128 x 8 x 8 cuboids, no skipping,
 * the scalar loop. Camera, TF, size and traversal are kept. */
void cb_render_params_paper(cb_render_params *p);

/* Largest width * height cb_render accepts. */
#define CB_MAX_PIXELS (16384L * 16384L)

/* Most screen tiles (tasks) a frame is cut into (w / task_tile by
 * h / task_tile): each has its statistics and its share of the bins, so
 * task_tile=1 on a large frame would take gigabytes. */
#define CB_MAX_TASKS 65536L

/* Most cuboids cuboid order cuts a volume into (a fixed cuboid, or the
 * volume over cuboid_budget): the visit table, screen boxes and bins take
 * about 30 bytes a cuboid per frame. */
#define CB_MAX_CUBOIDS (1L << 22)

/* What a frame did; filled by cb_render when not NULL. */
typedef struct cb_render_stats {
	long long rays;		   /* pixels whose ray meets the volume */
	long long samples;	   /* samples in the rays' intervals */
	long long samples_skipped; /* of those, jumped over in empty space
				      (the vector loops may count some past
				      a ray's termination, which they walk
				      with the rays still going, and
				      composite a few identity samples that
				      the scalar loop jumps: the count
				      depends on the loop, the image not) */
	int skipping;		   /* empty-space skipping was on */
	long long cuboids;	   /* cuboid visits (cuboid order) */
	long long ray_resumes;	   /* cuboid order: rays resumed by a visit
				      (the scalar path), or rays with samples
				      left in the packets a visit marched */
	long long late_rays;	   /* rays the cuboid pass left with samples
				      to composite, completed by the final
				      sweep (should be 0; with skipping and a
				      vector loop: those whose colour or
				      transmittance the sweep changed) */
	cb_isa isa;		   /* the sample loop that ran (never auto) */
	/* Cuboid order's vector path (docs/DESIGN.md, Traversals): */
	long long packet_visits; /* packets of 4 x 4 rays a visit marched
				    or found with no ray in the cuboid */
	long long cuboids_idle;	 /* binned cuboids not visited: no ray left
				    in their footprint in that tile */
	long long lane_steps;	 /* vector loop iterations x lanes (only
				    with count_lanes: counting costs the
				    loop a little) */
	long long lane_samples;	 /* samples those lanes composited (lane
				    use = lane_samples / lane_steps; only
				    with count_lanes) */
} cb_render_stats;

/* cb_render_params.skip: skip empty space where it pays. Per frame: when
 * the transfer function leaves at least 5 % of the volume's bricks empty
 * (measured in docs/BENCHMARKS.md, section 4). cb_render_stats.skipping
 * says which way a frame went. */
#define CB_SKIP_AUTO (-1)

/*
 * Renders vol with params into rgb (width * height * 3 bytes, rows top to
 * bottom). Every algorithm, cuboid size, tile size and thread count yields
 * the same bytes. pf may be NULL (serial). Returns CB_E_INVALID for bad
 * parameters (err names the parameter) and CB_E_NOMEM if scratch memory
 * cannot be had.
 */
int cb_render(const cb_volume *vol, const cb_render_params *params,
	      const cb_parallel_for *pf, uint8_t *rgb, cb_render_stats *stats,
	      cb_error *err);

/* One volume across processes, a frame in slabs of z: cb_render_slab and
 * the rest in cuboid_slab.h (docs/SCALING.md). */

/* Checks params without rendering (same errors as cb_render): every
 * field against its row of the parameter table (cb_param_check: ranges,
 * enum values, the TF's point count), then what no single row can say:
 * the pixel count, whether this CPU runs the loop isa names and whether
 * vol's storage suits it. */
int cb_render_params_check(const cb_volume *vol, const cb_render_params *p,
			   cb_error *err);

/* ---- render parameters: the one table ---------------------------------- */

/*
 * Every parameter that describes the picture or its traversal is one row
 * of one table (src/params.c): its name, which is `name=V` in a /render
 * query and `--name V` on the command line alike, its kind, the field it
 * sets, its range or values, its default and a line of help. The parser
 * below, the canonical form (the server's ETag), the tools' --help, the
 * server's GET /params and the per-field rules of cb_render_params_check
 * all walk that table, so a new parameter is one row plus its use.
 */
typedef enum cb_param_kind {
	CB_PARAM_NUMBER,  /* plain decimal ([-+]d[.d][e[-+]d]; no hex, inf
			     or nan), finite, in min..max: a double */
	CB_PARAM_INTEGER, /* decimal digits in min..max: an int */
	CB_PARAM_ENUM,	  /* one of values by name: an int-sized enum */
	CB_PARAM_FLAG,	  /* 0 or 1, or a spelling in values (all
			     aliases): an int */
	CB_PARAM_LIST,	  /* count whole numbers joined by 'x', each in
			     min..max, or "auto" for all 0: int[count] */
	CB_PARAM_TF,	  /* a cb_tf_parse spec: the const cb_tf * */
	CB_PARAM_STRING,  /* 1..max bytes of text: char[max + 1] */
	CB_PARAM_PRESET,  /* 0 or 1; 1 applies `preset` before any other
			     parameter of the same request: no field */
	CB_PARAM_BOX,	  /* count / 2 pairs lo,hi of whole numbers joined
			     by ',', 0 <= lo < hi <= max, or "off" for all
			     0: int[count] */
	CB_PARAM_PLANES	  /* up to count planes a,b,c,d joined by ';', each
			     number decimal in -max..max, (a, b, c) not 0,
			     or "off": a cb_clip */
} cb_param_kind;

/* cb_param.flags */
#define CB_PARAM_ZERO_OK 1u  /* 0 is allowed besides min..max */
#define CB_PARAM_MIN_OPEN 2u /* min itself is not: (min, max] */

/* One value of an enum row. */
typedef struct cb_param_value {
	const char *name;
	int value;
	int alias; /* 1: another spelling of an earlier entry's value,
		      accepted but never written */
} cb_param_value;

/* One row of a parameter table. */
typedef struct cb_param {
	const char *name;
	cb_param_kind kind;
	size_t offset; /* of the field in the struct the table fills
			  (cb_render_params for the library's table) */
	int count;     /* LIST: how many numbers */
	double min, max;
	unsigned flags;		      /* CB_PARAM_ZERO_OK, CB_PARAM_MIN_OPEN */
	const cb_param_value *values; /* ENUM (FLAG: other spellings);
					 ends with a NULL name */
	const char *def;	      /* the default, as a request writes it */
	const char *bare;   /* the value of a command-line --name given
			       without one; NULL: a value is needed */
	const char *preset; /* PRESET: what 1 sets, "name=v&name=v..." */
	const char *arg;    /* what the value is called in --help */
	const char *help;   /* one line */
} cb_param;

/* An older spelling that a request or a command line may still use. */
typedef struct cb_param_alias {
	const char *name;
	const char *target;  /* the row it sets */
	const char *target2; /* NULL, or a second row: then the value "AxB"
				sets target to A and target2 to B */
	const char *on;	     /* NULL: the value goes to target as it is;
				else the alias is a flag: 1 sets target to
				on, 0 to target's default */
	const char *arg;     /* what the value is called in --help */
} cb_param_alias;

/* The rows of the table, in their canonical order: i in 0..count-1
 * (cb_param_at gives NULL out of range). */
int cb_param_count(void);
const cb_param *cb_param_at(int i);
/* The row spelled exactly name (aliases are not rows), or NULL. */
const cb_param *cb_param_find(const char *name);

/* The aliases, as the rows; cb_param_alias_find(name) or NULL. */
int cb_param_alias_count(void);
const cb_param_alias *cb_param_alias_at(int i);
const cb_param_alias *cb_param_alias_find(const char *name);
/* One line saying what alias a stands for ("the same as isa=scalar"). */
int cb_param_alias_describe(const cb_param_alias *a, char *buf, size_t len);

/* "number", "integer", "enum", "flag", "list", "tf", "string", "preset". */
const char *cb_param_kind_name(cb_param_kind k);

/* Writes the values row allows ("1..160", "0 or 512..16777216",
 * "(0, 1]", "pixel, tiled, cuboid", "XxYxZ with sides 1..16384, or auto")
 * to buf, the text every error and --help line uses. Returns the length
 * (truncated to fit). */
int cb_param_range(const cb_param *row, char *buf, size_t len);

/*
 * Parses value by row's rules into the field at base + row->offset; on
 * error the field is unchanged and err says "NAME: 'VALUE' is ..." with
 * the allowed range or values. Any row kind but TF and PRESET, of any
 * table (base is the struct that table fills). CB_E_INVALID on error.
 */
int cb_param_parse(const cb_param *row, void *base, const char *value,
		   cb_error *err);

/* Checks the field at base + row->offset against row's range or values:
 * the rule cb_param_parse applies, for values that did not come from
 * text. TF rows check the point count; PRESET rows pass. */
int cb_param_check(const cb_param *row, const void *base, cb_error *err);

/* Writes the field at base + row->offset as canonical text, the one
 * spelling cb_param_parse reads back to the same value (numbers exact:
 * %.17g; enums by their first name; a TF as its points). Returns the
 * length, or -1 when buf is too small (or a TF point has no spec). */
int cb_param_format(const cb_param *row, const void *base, char *buf,
		    size_t len);

/*
 * The one parser of a render parameter: sets the row (or alias) name of p
 * from value by the table's rules, range included. A TF is parsed into
 * *tf, caller-provided storage that p->tf then points at (NULL tf: a tf
 * parameter is an error); the preset "paper" applies its settings.
 * CB_E_INVALID for an unknown name or a bad value; err names the
 * parameter as given and what it allows; p is unchanged then.
 */
int cb_render_params_set(cb_render_params *p, cb_tf *tf, const char *name,
			 const char *value, cb_error *err);

/*
 * Sets the n pairs names[i] = values[i] on p as one request: presets
 * first, whatever their position (so paper=1&compositing=front-to-back is
 * the paper's loop composited front to back), then the others in order.
 * An unknown name, a NULL value, or a row given twice (also through an
 * alias: size and w) is CB_E_INVALID with err naming it; p may then be
 * partly set.
 */
int cb_render_params_set_list(cb_render_params *p, cb_tf *tf, int n,
			      const char *const *names,
			      const char *const *values, cb_error *err);

/*
 * Writes every row of p but the presets as "name=value&name=value..." in
 * table order, each value canonical (cb_param_format; tf NULL as grey's
 * points). Two parameter sets give the same text exactly when every field
 * is the same, and cb_render_params_set of each pair gives p back. Returns
 * the length, or -1 when buf is too small.
 */
int cb_render_params_format(const cb_render_params *p, char *buf, size_t len);

/* ---- image encoding --------------------------------------------------- */

/*
 * Encodes an RGB8 image (rows top to bottom, stride width*3) as PNG with
 * fast settings (zlib level 1, one fixed filter). On success *out is a
 * buffer from alloc (free with cb_free(alloc, *out)) of *out_size bytes.
 */
int cb_png_encode(const uint8_t *rgb, int width, int height,
		  const cb_allocator *alloc, uint8_t **out, size_t *out_size,
		  cb_error *err);

/* Writes the PNG of rgb to path (a thin wrapper of cb_png_encode). */
int cb_png_write_file(const char *path, const uint8_t *rgb, int width,
		      int height, cb_error *err);

/* Encodes an RGB8 image as JPEG (quality 1..100); as cb_png_encode. */
int cb_jpeg_encode(const uint8_t *rgb, int width, int height, int quality,
		   const cb_allocator *alloc, uint8_t **out, size_t *out_size,
		   cb_error *err);

#ifdef __cplusplus
}
#endif
#endif /* CUBOID_H */
