#!/usr/bin/env python3
"""Regenerates the seed corpora in tests/fuzz/corpus/<target>/.

Only needed when a seed is added or a target's input encoding changes; the
output is committed (small files, a few KiB each). Standard library only.
The malformed volume files of tests/bad/volumes are seeds of the loader
targets too (copied, in each target's input encoding).

    tests/fuzz/make-corpus.py          # from the repository root
"""
import gzip
import os
import shutil
import struct
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CORPUS = os.path.join(ROOT, "tests", "fuzz", "corpus")
BAD = os.path.join(ROOT, "tests", "bad", "volumes")


def target(name):
    d = os.path.join(CORPUS, name)
    shutil.rmtree(d, ignore_errors=True)
    os.makedirs(d)
    return d


def put(d, name, data):
    if isinstance(data, str):
        data = data.encode()
    with open(os.path.join(d, name), "wb") as f:
        f.write(data)


def bad_files(*exts):
    for n in sorted(os.listdir(BAD)):
        if n.endswith(exts):
            with open(os.path.join(BAD, n), "rb") as f:
                yield n, f.read()


# ---- fuzz_tf ---------------------------------------------------------------

d = target("fuzz_tf")
for i, s in enumerate([
    "grey", "ct-bone", "ct-soft", "mri", "rainbow", "GREY", "grey ", "nosuch",
    "0:0,0,0,0;40:0.157,0.157,0.157,0;255:1,1,1,0.3",
    "0:0,0,0,0", "255:1,1,1,1", " 0 : 0 , 0 , 0 , 0 ;\t255:1,1,1,1 ",
    "0:0,0,0,0;", "0:0,0,0,0;;1:1,1,1,1", "-0:0,0,0,0;+255:1,1,1,1",
    "0.5:0.25,0.125,1,0.000000000000001", "1e3:0,0,0,0", "0:0,0,0",
    "0:0,0,0,0,0", "10:0,0,0,0;10:1,1,1,1", "255.00000000001:1,1,1,1",
    "0:1.5,0,0,0", "0:0,0,0,-0.1", "0x10:0,0,0,0", "0:nan,0,0,0",
    "1234567890123456:0,0,0,0", ".5:.5,.5,.5,.5", "5.:1.,1.,1.,1.",
    ";".join("%d:0.5,0.5,0.5,0.5" % v for v in range(64)),
    ";".join("%d:0.5,0.5,0.5,0.5" % v for v in range(65)),
]):
    put(d, "seed%02d" % i, s)

# ---- fuzz_query ------------------------------------------------------------

d = target("fuzz_query")
for i, s in enumerate([
    "", "az=30&el=20", "az=30.0&w=512",
    "volume=ball&az=-45&el=89.9&dist=2.5&fov=45&ortho=0&w=64&h=48&tf=ct-bone"
    "&algo=pixel&interp=linear&format=jpeg&quality=50&step=0.5",
    "w=16&h=16&ortho=true&dist=0.001&algo=tiled",
    "tf=0%3A0%2C0%2C0%2C0%3B255%3A1%2C1%2C1%2C1&w=8&h=8",
    "tf=0:0,0,0,0;128:1,0,0,0.5;255:1,1,1,1&w=9&h=7&el=90",
    "w=16384&h=16384", "w=16385", "w=0", "w=-1", "w=1e3", "quality=101",
    "az=nan", "az=inf", "az=1e309", "az=1e-320", "az=0x1p3", "az= 1",
    "az=1&az=2", "az", "az=", "azz=1", "a=1&&b=2", "%zz=1", "%41z=1", "a=%00",
    "+=1", "volume=%2e%2e%2fetc%2fpasswd", "volume=" + "v" * 130,
    "step=0.05", "step=64.5", "dist=1e4", "dist=0.0001", "fov=0.5",
    "fov=160&az=1000000&el=-1000000", "format=jpg&quality=1", "format=gif",
    "interp=cubic", "algo=CUBOID", "ortho=2",
    "&".join("p%d=1" % k for k in range(33)),
    "w=16&h=12&compositing=back-to-front&interp=linear",
    "w=16&h=12&compositing=front-to-back&termination=0.5&skip=0",
    "w=9&h=9&termination=0.000001&algo=tiled&scalar=1",
    "w=8&h=8&cuboid=2x3x4&algo=cuboid&el=45",
    "w=8&h=8&cuboid=auto&cuboid_budget=512", "cuboid_budget=511",
    "w=8&h=8&paper=1&algo=pixel", "termination=0", "termination=1.5",
    "cuboid=0x1x1", "cuboid=16384x16384x16384&w=4&h=4", "skip=2",
    "w=12&h=10&isa=avx512&algo=tiled", "w=12&h=10&isa=avx2&interp=linear",
    "isa=scalar&paper=1&w=8&h=8", "isa=sse2",
]):
    put(d, "seed%02d" % i, s)

# ---- fuzz_rawname ----------------------------------------------------------

d = target("fuzz_rawname")
names = [n for n in sorted(os.listdir(BAD)) if n != "README.md"]
names += [
    "skull_256x256x256_uint8.raw", "dir/sub/a_b_c_1x2x3_float32.raw",
    "/abs/path/x_16384x1x1_int16.RAW", "_1x1x1_uint8.raw", "a__1x1x1_uint8.raw",
    "a_1x1x1_.raw", "a_1x1_uint8.raw", "a_1x1x1x1_uint8.raw", "a_01x001x1_int8.raw",
    "a_1X2X3_UINT16.raw", ".raw", "/.raw", "a/", "", "x.nii.gz", "x.tar.gz",
    "x.NRRD", ".hidden.nii", "phantom:shells:8", "phantom:ml:5", "phantom:foo:3",
    "phantom:shells:99999999999", "phantom:shells:", "phantom::4", "phantom:ml:0",
    "phantom:shells:8x", "n" * 200 + "_2x2x2_uint8.raw",
]
for i, s in enumerate(names):
    put(d, "seed%02d" % i, s)

# ---- volume files ----------------------------------------------------------

DT = {"uint8": (2, 8, "B"), "int16": (4, 16, "h"), "int32": (8, 32, "i"),
      "float32": (16, 32, "f"), "float64": (64, 64, "d"), "int8": (256, 8, "b"),
      "uint16": (512, 16, "H")}


def voxels(fmt, n, endian="<"):
    vals = []
    for i in range(n):
        if fmt in "fd":
            vals.append((i * 7 % 11) * 0.75 - 2.0)
        elif fmt == "B":
            vals.append(i * 37 % 256)
        elif fmt == "b":
            vals.append(i * 37 % 256 - 128)
        elif fmt in "hH":
            vals.append(i * 1001 % 30000)
        else:
            vals.append(i * 100003 % 2000000 - 1000000)
    return struct.pack(endian + fmt * n, *vals)


def nifti(dims, dtype, endian="<", pixdim=(1.0, 1.0, 1.0), slope=0.0,
          inter=0.0, vox_offset=352.0, ext=b"\0\0\0\0", data=None):
    code, bitpix, fmt = DT[dtype]
    h = bytearray(348)
    struct.pack_into(endian + "i", h, 0, 348)
    dim = [len(dims)] + list(dims) + [1] * (7 - len(dims))
    struct.pack_into(endian + "8h", h, 40, *dim)
    struct.pack_into(endian + "hh", h, 70, code, bitpix)
    struct.pack_into(endian + "8f", h, 76, 1.0, *pixdim, 0, 0, 0, 0)
    struct.pack_into(endian + "fff", h, 108, vox_offset, slope, inter)
    h[344:348] = b"n+1\0"
    n = 1
    for x in dims:
        n *= x
    if data is None:
        data = voxels(fmt, n, endian)
    pad = b"\0" * max(0, int(vox_offset) - 348 - len(ext))
    return bytes(h) + ext + pad + data


good_nii = {
    "u8_4x3x2.nii": nifti((4, 3, 2), "uint8"),
    "s16_3x3x3.nii": nifti((3, 3, 3), "int16", pixdim=(0.5, 1.0, 2.0)),
    "s16be_2x2x2.nii": nifti((2, 2, 2), "int16", endian=">"),
    "f32_scaled_3x2x2.nii": nifti((3, 2, 2), "float32", slope=2.0, inter=-1.0),
    "f64_2x2x3.nii": nifti((2, 2, 3), "float64"),
    "i32_2x3x2.nii": nifti((2, 3, 2), "int32", slope=-1.0),
    "u16_1x1x1.nii": nifti((1, 1, 1), "uint16"),
    "i8_4d1_2x2x2.nii": nifti((2, 2, 2, 1), "int8"),
    "f32_nan.nii": nifti((2, 2, 2), "float32", data=struct.pack(
        "<8f", float("nan"), float("inf"), -float("inf"), 0, 1, 2, 3, 1e30)),
    "u8_ext_offset.nii": nifti((2, 2, 2), "uint8", vox_offset=368.0,
                               ext=b"\1\0\0\0" + struct.pack("<ii", 16, 4) + b"hi\0\0"),
}

d = target("fuzz_load_nii")
for n, b in good_nii.items():
    put(d, n, b)
for n, b in bad_files(".nii", ".nii.gz"):
    put(d, "bad_" + n, b)

d = target("fuzz_load_niigz")
for i, (n, b) in enumerate(good_nii.items()):
    mode = [0, 1, 2, 4 * 20 + 1, 4 * 3 + 2][i % 5]
    put(d, "m%d_%s" % (mode, n), bytes([mode]) + b)
for n, b in bad_files(".nii.gz", ".nii"):
    put(d, "asis_" + n, bytes([3]) + b)

# NRRD


def nrrd_header(typ, sizes, enc="raw", endian=None, extra="", data_file=None):
    h = "NRRD0004\n# fuzz seed\ntype: %s\ndimension: %d\nsizes: %s\nencoding: %s\n" % (
        typ, len(sizes), " ".join(map(str, sizes)), enc)
    if endian:
        h += "endian: %s\n" % endian
    h += extra
    if data_file:
        h += "data file: %s\n" % data_file
    return h


good_nrrd = {}
good_nrrd["u8_raw.nrrd"] = nrrd_header("uchar", (4, 3, 2)).encode() + b"\n" + voxels("B", 24)
good_nrrd["s16_gzip.nrrd"] = (nrrd_header("short", (3, 2, 2), "gzip", "little",
                                          "spacings: 0.5 1 2\n").encode() + b"\n" +
                              gzip.compress(voxels("h", 12), mtime=0))
good_nrrd["u16_be.nrrd"] = nrrd_header("ushort", (2, 2, 2), "raw", "big").encode() + b"\n" + voxels("H", 8, ">")
good_nrrd["f32_ascii.nrrd"] = (nrrd_header("float", (2, 2, 2), "ascii") + "\n" +
                               " ".join("%g" % (k * 0.5 - 1) for k in range(8)) + "\n").encode()
good_nrrd["f64_dirs.nrrd"] = (nrrd_header(
    "double", (2, 3, 2), "raw", "little",
    "space: left-posterior-superior\nspace directions: (1,0,0) (0,2,0) (0,0,0.5)\n"
    "space origin: (0,0,0)\n").encode() + b"\n" + voxels("d", 12))
good_nrrd["i32_hex.nrrd"] = (nrrd_header("int", (1, 2, 2), "hex", "little") + "\n" +
                             voxels("i", 4).hex() + "\n").encode()
good_nrrd["i8_skip.nrrd"] = (nrrd_header("signed char", (2, 2, 2), "raw", None,
                                         "byte skip: 4\n").encode() + b"\n" + b"SKIP" + voxels("b", 8))
good_nrrd["u8_2member.nrrd"] = (nrrd_header("uint8", (2, 2, 4), "gz").encode() + b"\n" +
                                gzip.compress(voxels("B", 8), mtime=0) + gzip.compress(voxels("B", 8)[::-1], mtime=0))

d = target("fuzz_load_nrrd")
for n, b in good_nrrd.items():
    put(d, n, b)
for n, b in bad_files(".nrrd", ".nhdr"):
    put(d, "bad_" + n, b)

d = target("fuzz_load_nhdr")
MARK = b"\n#DATA#\n"
put(d, "raw.nhdr", nrrd_header("uchar", (4, 3, 2), data_file="d.raw").encode() + MARK + voxels("B", 24))
put(d, "gzip.nhdr", nrrd_header("short", (2, 2, 3), "gzip", "little",
                                data_file="d.raw.gz").encode() + MARK + voxels("h", 12))
put(d, "short.nhdr", nrrd_header("float", (2, 2, 2), "raw", "little",
                                 data_file="d.raw").encode() + MARK + voxels("f", 3))
put(d, "missing.nhdr", nrrd_header("uchar", (2, 2, 2), data_file="nosuch.raw").encode())
put(d, "list.nhdr", nrrd_header("uchar", (2, 2, 2), data_file="LIST 2").encode() +
    b"d.raw\nd.raw" + MARK + voxels("B", 4))
put(d, "skip.nhdr", nrrd_header("ushort", (2, 2, 2), "raw", "big", "byte skip: -1\n",
                                data_file="d.raw").encode() + MARK + b"HEAD" + voxels("H", 8, ">"))
put(d, "ascii.nhdr", nrrd_header("double", (2, 1, 2), "ascii", None, "line skip: 1\n",
                                 data_file="d.raw").encode() + MARK + b"comment\n1 2 3 4\n")
for n, b in bad_files(".nhdr"):
    put(d, "bad_" + n, b)

# ---- fuzz_load_raw ---------------------------------------------------------
# byte 0..2 dims - 1 (mod 24), byte 3 type (bit 7: size as is), byte 4
# sidecar length, sidecar, data.

TYPES = ["uint8", "int8", "uint16", "int16", "float32"]
FMT = {"uint8": "B", "int8": "b", "uint16": "H", "int16": "h", "float32": "f"}


def raw_seed(dims, typ, sidecar=b"", as_is=False, data=None):
    n = dims[0] * dims[1] * dims[2]
    if data is None:
        data = voxels(FMT[typ], n)
    t = TYPES.index(typ) | (0x80 if as_is else 0)
    return bytes([dims[0] - 1, dims[1] - 1, dims[2] - 1, t, len(sidecar)]) + sidecar + data


d = target("fuzz_load_raw")
put(d, "u8", raw_seed((4, 4, 4), "uint8"))
put(d, "i8", raw_seed((3, 2, 5), "int8"))
put(d, "u16_sidecar", raw_seed((2, 3, 4), "uint16", b'{"spacing": [1, 2, 3]}'))
put(d, "s16_sidecar_other", raw_seed((5, 1, 2), "int16", b'{"origin": [0, 0, 0], "spacing": [0.5, 0.5, 1.5]}'))
put(d, "f32_specials", raw_seed((2, 2, 2), "float32", data=struct.pack(
    "<8f", float("nan"), float("inf"), -float("inf"), 0, 1, 2, 3, -1e30)))
put(d, "f32_const", raw_seed((3, 3, 3), "float32", data=struct.pack("<27f", *([2.5] * 27))))
put(d, "truncated_asis", raw_seed((4, 4, 4), "uint8", as_is=True, data=b"\1" * 63))
put(d, "long_asis", raw_seed((2, 2, 2), "uint16", as_is=True, data=b"\1" * 17))
put(d, "badjson", raw_seed((2, 2, 2), "uint8", b"{not json"))
put(d, "badspacing", raw_seed((2, 2, 2), "uint8", b'{"spacing": [0, -1, 2]}'))
put(d, "shortspacing", raw_seed((2, 2, 2), "uint8", b'{"spacing": [1, 2]}'))
put(d, "array", raw_seed((2, 2, 2), "uint8", b"[1, 2, 3]"))
put(d, "tiny_spacing", raw_seed((2, 2, 2), "uint8", b'{"spacing": [1e-29, 1, 1e29]}'))
put(d, "max_dims", raw_seed((24, 24, 12), "uint8"))
put(d, "one_voxel", raw_seed((1, 1, 1), "uint8"))

print("corpora written to", CORPUS, file=sys.stderr)
