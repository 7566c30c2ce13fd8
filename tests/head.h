/* head.h - the asymmetric synthetic head the orientation tests share
 * (head.c, in build/libcuboidtest.a): test_orient.c writes it as NIfTI
 * and NRRD in several layouts, test_dicom.c as DICOM series. The helpers
 * assert with cmocka, so only cmocka tests call them. */
#ifndef CUBOID_TEST_HEAD_H
#define CUBOID_TEST_HEAD_H

#include "cuboid.h"

#include <stdint.h>

/* The head: storage order LPS (x toward the patient's left, y
 * posterior, z superior), N voxels of spacing SP, at T. */
enum { NX = 20, NY = 24, NZ = 18 };
extern const int N[3];
extern const double SP[3];
/* Where the head lies: world (RAS+ mm) = A * (x, y, z, 1). */
extern const double T[3];

/* The head's voxel (x, y, z): a nose (anterior), a left ear, noise
 * outside. */
uint8_t head(int x, int y, int z);

/* A = diag(-sx, -sy, sz) with origin T: the storage affine. */
void storage_affine(double a[4][4]);

/* A file layout: file axis c holds head axis src[c], reversed when
 * rev[c]. */
typedef struct layout {
	int src[3], rev[3];
} layout;
extern const layout RAS, LAS, SRA, LPS;

/* The file's voxels (x fastest, malloc'd) and dims. */
uint8_t *file_voxels(const layout *l, int fd[3]);

/* The file's affine: the same world place as storage_affine, turned by
 * deg degrees about the superior axis (counter-clockwise seen from
 * above). */
void file_affine(const layout *l, double deg, double f[4][4]);

/* Writes path as NIfTI with libniftiio: an sform from sf and a qform
 * from qf where not NULL (the codes 0 where NULL). */
void write_nifti(const char *path, const layout *l, double sf[4][4],
		 double qf[4][4]);

/* The head as the library's plain volume: no orientation (LPS). */
cb_volume *head_volume(void);

/* Same dims, spacing and voxel bytes as the head. */
void assert_head_voxels(const cb_volume *v);

/* Every entry of v's affine within tol of want's. */
void assert_affine(const cb_volume *v, double want[4][4], double tol);

/* Renders: the defaults, W x H, from az, el. */
enum { W = 56, H = 48 };
cb_render_params view(double az, double el);

/* v rendered from az, el with interp and a fixed TF (malloc'd RGB). */
uint8_t *render(const cb_volume *v, double az, double el, cb_interp interp);

#endif
