#!/bin/sh
# Regenerates tests/bad/volumes/: small malformed volume files, one problem
# each, for tests/test_load.c (which holds the expected error of each and
# checks that every file here is covered). The outputs are committed; run
# this only to change the corpus. Needs perl and gzip (both in Debian base).
set -eu
cd "$(dirname "$0")/volumes"
rm -f -- *.raw *.json *.nii *.nii.gz *.nrrd *.nhdr *.xyz

# bytes N: N bytes of a repeating pattern.
bytes() { perl -e 'print chr($_ % 251) for 0 .. $ARGV[0] - 1' "$1"; }
# noise N: N bytes that do not compress (a fixed LCG).
noise() {
	perl -e 'my $x = 1; for (1 .. $ARGV[0]) {
		$x = ($x * 1103515245 + 12345) % 2147483648;
		print chr(($x >> 16) & 255) }' "$1"
}

# ---- raw: name_XxYxZ_type.raw ----
bytes 63 > truncated_4x4x4_uint8.raw
bytes 65 > toolong_4x4x4_uint8.raw
: > empty_4x4x4_uint16.raw
bytes 53 > oddsize_3x3x3_uint16.raw
bytes 64 > lying_16384x16384x16384_float32.raw
bytes 1 > toobig_16385x1x1_uint8.raw
bytes 4 > overflow_99999999999999999999x2x2_uint8.raw
bytes 16 > zerodim_0x4x4_uint8.raw
bytes 32 > badtype_2x2x2_uint32.raw
bytes 16 > twodims_4x4_uint8.raw
for s in badjson badspacing shortspacing notobject farspacing; do
	bytes 8 > ${s}_2x2x2_uint8.raw
done
printf '{ "spacing": [1, 2, 3 \n' > badjson.json
printf '{"spacing": [1, 0, -2]}\n' > badspacing.json
printf '{"spacing": [1, 2]}\n' > shortspacing.json
printf '[1, 2, 3]\n' > notobject.json
printf '{"spacing": [0.001, 0.001, 1]}\n' > farspacing.json

# ---- NIfTI-1 ----
# nifti FILE SIZEOF_HDR MAGIC DATATYPE BITPIX DIM0 DIM1..DIM7: a 348-byte
# header, 4 bytes of extension flag, vox_offset 352; no data.
nifti() {
	perl -e '
	my ($sz, $magic, $dt, $bp, @dim) = @ARGV;
	my $h = pack("l<", $sz) . "\0" x 36;              # 0..39
	$h .= pack("s<8", @dim);                          # 40 dim[8]
	$h .= pack("f<3", 0, 0, 0) . pack("s<", 0);       # 56 intent
	$h .= pack("s<s<s<", $dt, $bp, 0);                # 70 datatype...
	$h .= pack("f<8", 1, 1, 1, 1, 1, 1, 1, 1);        # 76 pixdim
	$h .= pack("f<f<f<", 352, 0, 0);                  # 108 offset, scl
	$h .= "\0" x (344 - length $h);
	$h .= pack("a4", $magic);                         # 344 magic
	print $h, "\0" x 4;' "$@"
}
: > empty.nii
nifti 348 n+1 2 8 3 4 4 4 1 1 1 1 | head -c 100 > shortheader.nii
nifti 348 xyz 2 8 3 4 4 4 1 1 1 1 > badmagic.nii
{ nifti 348 n+1 4 16 3 8 8 8 1 1 1 1; bytes 100; } > truncated.nii
{ nifti 348 n+1 2 8 4 4 4 4 2 1 1 1; bytes 128; } > fourd.nii
{ nifti 348 n+1 2 8 2 4 4 1 1 1 1 1; bytes 16; } > twod.nii
{ nifti 348 n+1 2 8 3 20000 1 1 1 1 1 1; bytes 64; } > bigdim.nii
{ nifti 348 n+1 32 64 3 2 2 2 1 1 1 1; bytes 64; } > complex.nii
{ nifti 348 n+1 2 8 3 4 0 4 1 1 1 1; bytes 16; } > zerodim.nii
{ nifti 348 n+1 2 8 3 -5 4 4 1 1 1 1; bytes 16; } > negdim.nii
{ nifti 540 n+2 2 8 3 2 2 2 1 1 1 1; bytes 8; } > nifti2.nii
{ printf '\037\213\010\000\000\000\000\000\000\003'; bytes 200; } > corrupt.nii.gz
{ nifti 348 n+1 4 16 3 16 16 16 1 1 1 1; bytes 8192; } | gzip -n -9 |
	head -c 300 > truncated.nii.gz
{ nifti 348 n+1 4 16 3 16 16 16 1 1 1 1; noise 8192; } | gzip -n -9 |
	head -c 2000 > truncdata.nii.gz
{ nifti 348 n+1 2 8 3 2 2 2 1 1 1 1; bytes 8; } | gzip -n -9 |
	perl -e 'local $/; my $z = <STDIN>;
		substr($z, -8, 1) = chr(ord(substr($z, -8, 1)) ^ 0x55);
		print $z' > badcrc.nii.gz

# ---- NRRD ----
nrrd() { # nrrd TYPE DIM SIZES ENCODING [EXTRA-LINE]
	printf 'NRRD0004\ntype: %s\ndimension: %s\nsizes: %s\nencoding: %s\n' \
		"$1" "$2" "$3" "$4"
	[ $# -lt 5 ] || printf '%s\n' "$5"
}
: > empty.nrrd
printf 'hello, not a nrrd\n' > badmagic.nrrd
{ nrrd uchar 3 '4 4 4' raw; echo; bytes 10; } > truncated.nrrd
{ nrrd uchar 3 '4 4 4' gzip; echo; printf '\037\213\010\000\000\000\000\000\000\003'; bytes 40; } > corruptgz.nrrd
{ nrrd uchar 2 '4 4' raw; echo; bytes 16; } > twod.nrrd
{ nrrd uchar 4 '3 2 2 2' raw; echo; bytes 24; } > vector.nrrd
{ nrrd uchar 3 '100000 100000 100000' raw; echo; bytes 10; } > hugesizes.nrrd
{ nrrd uchar 3 '100000000000 100000000000 100000000000' raw; echo; bytes 10; } > overflow.nrrd
{ nrrd uint64 3 '2 2 2' raw 'endian: little'; echo; bytes 64; } > uint64.nrrd
{ nrrd foo 3 '2 2 2' raw; echo; bytes 8; } > badheader.nrrd
nrrd uchar 3 '2 2 2' raw 'data file: missingdata.raw' > missingdata.nhdr
nrrd uchar 3 '4 4 4' raw 'data file: shortdata.raw' > shortdata.nhdr
bytes 3 > shortdata.raw
{ printf 'NRRD0004pi\ntype: uchar\ndimension: 3\nsizes: 2 2 2\nencoding: raw\n\n'; bytes 8; } > magicline.nrrd
nrrd uchar 3 '2 2 2' raw 'data file: LIST' > multifile.nhdr
nrrd uchar 3 '2 2 2' raw 'data file: part%d.raw 1 2 1' > pattern.nhdr
nrrd uchar 3 '2 2 2' raw 'data file: /dev/zero' > absdata.nhdr
nrrd uchar 3 '2 2 2' raw 'data file: ../escape.raw' > escape.nhdr
nrrd uchar 3 '2 2 2' raw 'data file: .' > dirdata.nhdr
nrrd uchar 3 '2 2 2' raw 'Data File: /dev/zero' > upperkey.nhdr
printf 'NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 2 2\nencoding: raw\rdata file: /dev/zero\n' > crline.nhdr
{ printf 'NRRD0004\n'; i=0; while [ $i -lt 1400 ]; do
	printf '# a comment line that makes the header longer than 64 KiB\n'; i=$((i + 1)); done
  printf 'type: uchar\ndimension: 3\nsizes: 2 2 2\nencoding: raw\ndata file: /dev/zero\n'; } > longheader.nhdr
nrrd uchar 3 '2 2 2' raw 'data file: shortdata.raw ' > trailblank.nhdr
nrrd uchar 3 '2 2 2' raw 'data file: -' > stdin.nhdr

# ---- no known extension ----
bytes 16 > unknown.xyz
ls | wc -l
