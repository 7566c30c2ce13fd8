/*
 * volpack_bench.c - VolPack 1.0b3 (shear-warp) driver for the peers
 * benchmark (bench/peers/peers.py).
 *
 *   volpack_bench --mode classified|raw [--size WxH] FILE.raw X Y Z [SX SY SZ]
 *
 * Loads a headerless uint8 volume (x fastest), sets the benchmark's
 * transfer function (grey, colour v/255; opacity 0 up to 40, then linear
 * to 0.3 at 255) and, in classified mode, preprocesses it with
 * vpClassifyVolume (VolPack's run-length-encoded copies, one per
 * principal axis); that time is reported separately. Raw mode renders
 * with vpRenderRawVolume, classifying on the fly, with no octree.
 *
 * Then it serves commands on stdin, one per line, answering on stdout
 * with lines that start with "@@ " (anything else is noise):
 *   render AZ EL FRAMES [OUT.png]  one warm-up frame, then FRAMES timed
 *                                  frames; "@@ ok MS MS ..."
 *   quit
 *
 * The camera follows src/camera.c: the eye on the direction
 * (cos el sin az, -cos el cos az, sin el) from the volume centre, right
 * = (cos az, sin az, 0), up = right x forward, and the window is the
 * bounding sphere's diameter across the image: cuboid-render's --ortho
 * fit. VolPack 1.0b3 has no perspective projection (vpWindow accepts
 * VP_PARALLEL only).
 */
#include <math.h>
#include <png.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <time.h>
#include <volpack.h>

static const double DEG = 3.14159265358979323846 / 180.0;

static void die_vp(vpContext *vpc, const char *what)
{
	fprintf(stderr, "volpack_bench: %s: %s\n", what,
		vpGetErrorString(vpGetError(vpc)));
	exit(1);
}

#define VP(call, what)                                                         \
	do {                                                                   \
		if ((call) != VP_OK)                                           \
			die_vp(vpc, what);                                     \
	} while (0)

static double now_ms(void)
{
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return ts.tv_sec * 1e3 + ts.tv_nsec / 1e6;
}

/* The image is VolPack's: row 0 at the bottom. PNG rows go top down. */
static int write_png(const char *path, const unsigned char *img, int w, int h)
{
	FILE *f = fopen(path, "wb");
	if (!f)
		return -1;
	png_structp png =
	    png_create_write_struct(PNG_LIBPNG_VER_STRING, NULL, NULL, NULL);
	png_infop info = png ? png_create_info_struct(png) : NULL;
	if (!png || !info || setjmp(png_jmpbuf(png))) {
		png_destroy_write_struct(&png, &info);
		fclose(f);
		return -1;
	}
	png_init_io(png, f);
	png_set_IHDR(png, info, (png_uint_32)w, (png_uint_32)h, 8,
		     PNG_COLOR_TYPE_GRAY, PNG_INTERLACE_NONE,
		     PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
	png_write_info(png, info);
	for (int y = h - 1; y >= 0; y--)
		png_write_row(png, (png_const_bytep)(img + (size_t)y * w));
	png_write_end(png, info);
	png_destroy_write_struct(&png, &info);
	return fclose(f) == 0 ? 0 : -1;
}

/* Sets VolPack's view for (az, el): model = spacing, view = our camera
 * basis, window = the bounding sphere. */
static void set_view(vpContext *vpc, const int dims[3], const double sp[3],
		     double az_deg, double el_deg)
{
	const double az = az_deg * DEG, el = el_deg * DEG;
	const double out[3] = {cos(el) * sin(az), -cos(el) * cos(az), sin(el)};
	const double right[3] = {cos(az), sin(az), 0.0};
	const double fwd[3] = {-out[0], -out[1], -out[2]};
	const double up[3] = {right[1] * fwd[2] - right[2] * fwd[1],
			      right[2] * fwd[0] - right[0] * fwd[2],
			      right[0] * fwd[1] - right[1] * fwd[0]};
	/* VolPack's object space: voxels scaled by 1/max(dims), centred.
	 * The model matrix restores the spacing (relative to the smallest,
	 * so an isotropic volume keeps the identity). */
	double smin = sp[0], maxdim = dims[0];
	for (int a = 1; a < 3; a++) {
		if (sp[a] < smin)
			smin = sp[a];
		if (dims[a] > maxdim)
			maxdim = dims[a];
	}
	double r2 = 0.0;
	for (int a = 0; a < 3; a++) {
		double e = dims[a] * (sp[a] / smin) / maxdim;
		r2 += 0.25 * e * e;
	}
	const double radius = sqrt(r2);

	vpMatrix4 m;
	VP(vpCurrentMatrix(vpc, VP_MODEL), "vpCurrentMatrix");
	VP(vpIdentityMatrix(vpc), "vpIdentityMatrix");
	VP(vpScale(vpc, sp[0] / smin, sp[1] / smin, sp[2] / smin), "vpScale");

	/* Eye coordinates: x right, y up. The manual says the viewer looks
	 * down -z, but vpWindow maps `near` to clip z = -1 and the viewport
	 * negates z, so in practice the eye sits on the -z side: with z =
	 * `out` the far half of the volume was composited in front (the
	 * 00- view showed the top of the head). Hence z = forward, a
	 * reflection that VolPack's factorisation takes as it is. */
	memset(m, 0, sizeof m);
	for (int a = 0; a < 3; a++) {
		m[0][a] = right[a];
		m[1][a] = up[a];
		m[2][a] = fwd[a];
	}
	m[3][3] = 1.0;
	VP(vpCurrentMatrix(vpc, VP_VIEW), "vpCurrentMatrix");
	VP(vpSetMatrix(vpc, m), "vpSetMatrix");

	VP(vpCurrentMatrix(vpc, VP_PROJECT), "vpCurrentMatrix");
	VP(vpIdentityMatrix(vpc), "vpIdentityMatrix");
	VP(vpWindow(vpc, VP_PARALLEL, -radius, radius, -radius, radius,
		    -2.0 * radius, 2.0 * radius),
	   "vpWindow");
	VP(vpCurrentMatrix(vpc, VP_MODEL), "vpCurrentMatrix");
}

int main(int argc, char **argv)
{
	int classified = -1, width = 512, height = 512, i = 1;
	for (; i + 1 < argc && !strncmp(argv[i], "--", 2); i += 2) {
		if (!strcmp(argv[i], "--mode") && !strcmp(argv[i + 1], "classified"))
			classified = 1;
		else if (!strcmp(argv[i], "--mode") && !strcmp(argv[i + 1], "raw"))
			classified = 0;
		else if (!strcmp(argv[i], "--size") &&
			 sscanf(argv[i + 1], "%dx%d", &width, &height) == 2 &&
			 width > 0 && height > 0 && width <= 8192 && height <= 8192)
			;
		else {
			fprintf(stderr, "volpack_bench: bad option %s %s\n",
				argv[i], argv[i + 1]);
			return 2;
		}
	}
	if (classified < 0 || (argc - i != 4 && argc - i != 7)) {
		fprintf(stderr, "usage: volpack_bench --mode classified|raw "
				"[--size WxH] FILE.raw X Y Z [SX SY SZ]\n");
		return 2;
	}
	const char *path = argv[i];
	int dims[3];
	double sp[3] = {1, 1, 1};
	for (int a = 0; a < 3; a++) {
		dims[a] = atoi(argv[i + 1 + a]);
		if (dims[a] < 2 || dims[a] > VP_MAX_VOLUME_DIM) {
			fprintf(stderr, "volpack_bench: bad dimension %s\n",
				argv[i + 1 + a]);
			return 2;
		}
		if (argc - i == 7) {
			sp[a] = atof(argv[i + 4 + a]);
			if (!(sp[a] > 0)) {
				fprintf(stderr, "volpack_bench: bad spacing\n");
				return 2;
			}
		}
	}
	const size_t nvox = (size_t)dims[0] * dims[1] * dims[2];
	unsigned char *voxels = malloc(nvox);
	FILE *f = fopen(path, "rb");
	if (!voxels || !f || fread(voxels, 1, nvox, f) != nvox) {
		fprintf(stderr, "volpack_bench: cannot read %zu bytes from %s\n",
			nvox, path);
		return 1;
	}
	fclose(f);

	vpContext *vpc = vpCreateContext();
	if (!vpc) {
		fprintf(stderr, "volpack_bench: vpCreateContext failed\n");
		return 1;
	}
	/* VolPack's voxel: its lookup shader indexes the colour table with a
	 * 2-byte field (meant for an encoded normal), so each voxel carries
	 * its value twice: a 2-byte colour index (field 0, the shade field)
	 * and the 1-byte value that the opacity table classifies (field 1);
	 * 4 bytes a voxel, the layout of VolPack's own examples. */
	typedef struct vp_voxel {
		unsigned short colour;
		unsigned char value;
		unsigned char pad;
	} vp_voxel;
	vp_voxel *vox = malloc(nvox * sizeof *vox);
	if (!vox) {
		fprintf(stderr, "volpack_bench: out of memory\n");
		return 1;
	}
	for (size_t k = 0; k < nvox; k++) {
		vox[k].colour = voxels[k];
		vox[k].value = voxels[k];
		vox[k].pad = 0;
	}
	free(voxels);
	VP(vpSetVolumeSize(vpc, dims[0], dims[1], dims[2]), "vpSetVolumeSize");
	VP(vpSetVoxelSize(vpc, (int)sizeof(vp_voxel), 2, 1, 1),
	   "vpSetVoxelSize");
	VP(vpSetVoxelField(vpc, 0, 2, (int)offsetof(vp_voxel, colour), 255),
	   "vpSetVoxelField");
	VP(vpSetVoxelField(vpc, 1, 1, (int)offsetof(vp_voxel, value), 255),
	   "vpSetVoxelField");
	if (nvox * sizeof *vox > 0x7fffffffu) {
		fprintf(stderr, "volpack_bench: volume too large for VolPack\n");
		return 2;
	}
	VP(vpSetRawVoxels(vpc, vox, (int)(nvox * sizeof *vox),
			  (int)sizeof *vox, dims[0] * (int)sizeof *vox,
			  dims[0] * dims[1] * (int)sizeof *vox),
	   "vpSetRawVoxels");

	/* The benchmark's transfer function (cuboid's "grey" preset). */
	static float opacity[256], colour[256];
	for (int v = 0; v < 256; v++) {
		opacity[v] = v <= 40 ? 0.0f : (float)(0.3 * (v - 40) / 215.0);
		/* VolPack's colours are on the 0..255 scale of the image. */
		colour[v] = (float)v;
	}
	VP(vpSetClassifierTable(vpc, 0, 1, opacity, sizeof opacity),
	   "vpSetClassifierTable");
	VP(vpSetLookupShader(vpc, 1, 1, 0, colour, sizeof colour, 0, NULL, 0),
	   "vpSetLookupShader");
	/* Voxels below half of VolPack's 8-bit opacity step are stored as
	 * transparent (they would quantise to 0 anyway). */
	VP(vpSetd(vpc, VP_MIN_VOXEL_OPACITY, 0.5 / 255.0), "VP_MIN_VOXEL_OPACITY");
	/* Early ray termination at the benchmark's threshold. */
	VP(vpSetd(vpc, VP_MAX_RAY_OPACITY, 0.99), "VP_MAX_RAY_OPACITY");

	unsigned char *image = malloc((size_t)width * height);
	if (!image) {
		fprintf(stderr, "volpack_bench: out of memory\n");
		return 1;
	}
	VP(vpSetImage(vpc, image, width, height, width, VP_LUMINANCE),
	   "vpSetImage");

	double prep_ms = 0.0;
	if (classified) {
		double t0 = now_ms();
		VP(vpClassifyVolume(vpc), "vpClassifyVolume");
		prep_ms = now_ms() - t0;
	}
	struct rusage ru;
	getrusage(RUSAGE_SELF, &ru);
	printf("@@ ready prep_ms=%.1f maxrss_mb=%.0f\n", prep_ms,
	       ru.ru_maxrss / 1024.0);
	fflush(stdout);

	char line[4096];
	while (fgets(line, sizeof line, stdin)) {
		char cmd[32], out[4000] = "";
		double az, el;
		int frames;
		int n = sscanf(line, "%31s %lf %lf %d %3999s", cmd, &az, &el,
			       &frames, out);
		if (n >= 1 && !strcmp(cmd, "quit"))
			break;
		if (n < 4 || strcmp(cmd, "render") != 0 || frames < 1 ||
		    frames > 1000) {
			printf("@@ error bad command\n");
			fflush(stdout);
			continue;
		}
		set_view(vpc, dims, sp, az, el);
		double *ms = malloc(sizeof *ms * (size_t)frames);
		if (!ms)
			return 1;
		for (int i = -1; i < frames; i++) {
			double t0 = now_ms();
			if (classified)
				VP(vpRenderClassifiedVolume(vpc),
				   "vpRenderClassifiedVolume");
			else
				VP(vpRenderRawVolume(vpc), "vpRenderRawVolume");
			double t = now_ms() - t0;
			if (i >= 0)
				ms[i] = t;
		}
		if (out[0] && write_png(out, image, width, height)) {
			printf("@@ error cannot write %s\n", out);
			fflush(stdout);
			free(ms);
			continue;
		}
		printf("@@ ok");
		for (int i = 0; i < frames; i++)
			printf(" %.3f", ms[i]);
		printf("\n");
		fflush(stdout);
		free(ms);
	}
	vpDestroyContext(vpc);
	free(image);
	free(vox);
	return 0;
}
