#!/bin/sh
# Renders the README's pictures (docs/img/*.png) with build/cuboid-render:
# the real MRI ch2 (Debian's mricron-data, fetched by fetch-mricron.sh) in
# each blend mode, cropped, clipped and shaded. Every picture's command line is
# printed, and the README shows the same ones; and the viewer screenshot
# that the browser test (make test) saved.
#   scripts/make-gallery.sh [OUTDIR]      (default docs/img)
set -eu
cd "$(dirname "$0")/.."
out=${1:-docs/img}
[ -x build/cuboid-render ] || make -j2 all
scripts/fetch-mricron.sh volumes/
vol=volumes/ch2.nii.gz
[ -s "$vol" ] || { echo "make-gallery: no $vol (mricron-data)" >&2; exit 1; }
mkdir -p "$out"

shot() {
	name=$1
	shift
	echo "build/cuboid-render --volume $vol $* -o $out/$name.png"
	build/cuboid-render --volume "$vol" --w 320 --h 320 "$@" \
		-o "$out/$name.png" >/dev/null
}

# ch2 is 181 x 217 x 181 voxels, stored (as every volume is, reordered at
# load) x toward the patient's left, y posterior, z superior; az 0 is the
# anterior view, 90 the patient's left, 180 the back of the head
# (docs/SERVER.md, "World coordinates"). The views below show what they
# showed before volumes had an orientation (ch2 was then seen with its
# file's RAS axes as storage: every azimuth 180 degrees round).
shot ch2-composite --tf mri --interp linear --az 300 --el 10
shot ch2-mip --mip 1 --az 300 --el 10
shot ch2-average --tf xray --blend average --interp linear --az 270 --el 0
# MinIP of an axial slab seen from above: the dark ventricles and sulci
shot ch2-minip-slab --tf xray --blend minip --interp linear --az 180 --el 90 \
	--crop 0,181,0,217,80,100
shot ch2-crop --tf mri --interp linear --az 300 --el 10 \
	--crop 90,181,0,217,0,181
shot ch2-clip --tf mri --interp linear --az 330 --el 30 \
	--clip "-0.6,0.4,-1,141.8"
# Shaded (Blinn-Phong headlight on the gradients): the same view as the
# first, the clip plane's cut, and a light from the upper left
shot ch2-shaded --tf mri --interp linear --az 300 --el 10 --shade 1
shot ch2-shaded-clip --tf mri --interp linear --az 330 --el 30 \
	--clip "-0.6,0.4,-1,141.8" --shade 1
shot ch2-shaded-light --tf mri --interp linear --az 300 --el 10 --shade 1 \
	--light -45,35 --specular 0.4
# Isosurfaces: the scalp (value 60), and at 100 behind the clip plane
shot ch2-iso --tf mri --interp linear --az 300 --el 10 --blend iso --iso 60
shot ch2-iso-clip --tf mri --interp linear --az 330 --el 30 --blend iso \
	--iso 100 --clip "-0.6,0.4,-1,141.8"
# Gradient opacity: a denser TF, shaded, cut by the clip plane, without
# and with the ramp (flat regions fade, the folds of the cut stay)
skin="0:0,0,0,0;30:0.9,0.7,0.6,0;60:0.9,0.7,0.6,0.25;255:1,1,1,0.6"
shot ch2-dense-clip --tf "$skin" --interp linear --az 330 --el 30 \
	--clip "-0.6,0.4,-1,141.8" --shade 1
shot ch2-dense-clip-gradopacity --tf "$skin" --interp linear --az 330 \
	--el 30 --clip "-0.6,0.4,-1,141.8" --shade 1 --grad_opacity 3,20

# VTK's shaded picture beside ours, as the shaded peers run last kept it
# (BLEND=shaded OUT=build/peers-shaded bench/peers/run.sh: cuboid left,
# VTK right; the grey TF of the peers, view obl1)
if [ -s build/peers-shaded/ch2-obl1-montage.png ]; then
	cp build/peers-shaded/ch2-obl1-montage.png "$out/vtk-shaded-ch2.png"
	echo "build/peers-shaded/ch2-obl1-montage.png -> $out/vtk-shaded-ch2.png"
else
	echo "make-gallery: no shaded peers montage (BLEND=shaded OUT=build/peers-shaded bench/peers/run.sh)" >&2
fi

# The viewer as its browser test last saw it (make test writes it).
if [ -s build/e2e/viewer.png ]; then
	cp build/e2e/viewer.png "$out/viewer.png"
	echo "build/e2e/viewer.png (tests/e2e/browser.sh) -> $out/viewer.png"
else
	echo "make-gallery: no build/e2e/viewer.png yet (make test makes it)" >&2
fi
