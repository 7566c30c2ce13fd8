/* orient.h - affines, axis codes and the reordering plan (orient.c;
 * internal). World coordinates are RAS+ millimetres; affines map voxel
 * indices (the centre of voxel (i, j, k)) to them, a[row][column], the
 * last row 0, 0, 0, 1. */
#ifndef CUBOID_ORIENT_H
#define CUBOID_ORIENT_H

#include "cuboid.h"

/* How a file's voxels go into storage: storage axis r holds file axis
 * perm[r], reversed when flip[r]. */
typedef struct cb__orient {
	int perm[3], flip[3];
	int dims[3];	     /* storage dims: dims[perm[r]] */
	double spacing[3];   /* the storage axes' lengths in the affine */
	double affine[4][4]; /* storage voxel -> world */
	char axes[4];	     /* storage axis codes (RLAPSI), "LPS" when
				axis-aligned */
	char file_axes[4];   /* the file's */
} cb__orient;

/* The direction code of each voxel axis of a: per column the world axis
 * it runs most nearly along, R or L, A or P, S or I. */
void cb__axis_codes(const double a[4][4], char out[4]);

/* CB_E_FORMAT, with a message naming path and what ("sform", "qform",
 * "space directions"), unless a is finite, non-singular and its axes
 * are perpendicular (rotations, flips and spacing only). */
int cb__affine_check(const double a[4][4], const char *path, const char *what,
		     cb_error *err);

/* Checks a (cb__affine_check) and plans the reordering of a file of dims
 * voxels to the storage order closest to LPS. */
int cb__orient_plan(const double a[4][4], const int dims[3], const char *path,
		    const char *what, cb__orient *o, cb_error *err);

/* 1 when the plan keeps the file's order. */
int cb__orient_is_identity(const cb__orient *o);

#endif
