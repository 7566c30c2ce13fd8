/* dicom_write.h - DICOM files for the tests, written with GDCM's own
 * writer (dicom_write.cpp, in build/libcuboidtest.a; C interface): the
 * test data is made in the tests, never checked in. */
#ifndef CUBOID_TEST_DICOM_WRITE_H
#define CUBOID_TEST_DICOM_WRITE_H

#ifdef __cplusplus
extern "C" {
#endif

/* One slice: a CT Image Storage file, MONOCHROME2, explicit VR little
 * endian. */
typedef struct dicom_slice {
	int cols, rows;
	int bits, sign;	    /* 8 or 16; signed when sign */
	const void *pixels; /* cols * rows samples, x fastest */
	double ipp[3];	    /* Image Position (Patient), LPS mm */
	double iop[6];	    /* Image Orientation (Patient) */
	double spacing[2];  /* Pixel Spacing: row spacing, column spacing */
	double slope, intercept;
	const char *series_uid, *description; /* description NULL: none */
	int series_number, instance;	      /* series_number < 0: none */
	double window_center, window_width;   /* width 0: none */
} dicom_slice;

/* Writes s to path; 0, or -1 with a message on stderr. */
int dicom_write(const char *path, const dicom_slice *s);

/* Sets the US element (group, element) of the file at path to value
 * (a lying header); 0 or -1. */
int dicom_set_us(const char *path, int group, int element, unsigned value);

#ifdef __cplusplus
}
#endif

#endif
