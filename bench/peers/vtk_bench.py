#!/usr/bin/python3
"""VTK driver for the peers benchmark (bench/peers/peers.py).

Renders a headerless uint8 volume with VTK's vtkFixedPointVolumeRayCastMapper
(the CPU ray caster of ParaView and 3D Slicer) in a render window; run it
under `xvfb-run -a`.

    vtk_bench.py FILE.raw X Y Z [--spacing SX,SY,SZ] [--size WxH]
                 [--blend composite|mip|shaded]

Settings: sample distance 1 voxel (the smallest spacing), fixed (automatic
sample-distance and image-sample-distance adjustment off), linear
interpolation, no shading (--blend shaded: ShadeOn, VTK's default
coefficients and headlight), the benchmark's transfer function (grey, colour
v/255; opacity 0 up to 40, then linear to 0.3 at 255); --blend mip is the
mapper's maximum intensity blend (colour times opacity of the largest
value, as cuboid's blend=mip shows it). Early ray
termination and the mapper's space leaping over blocks of its min-max
volume are always on in this mapper (it stops a ray when the remaining
transparency falls below 0xff/0x8000, i.e. at opacity 0.992).

The camera replicates src/camera.c: focal point at the box centre, the eye
at distance radius / sin(fov / 2) (the bounding sphere just fills the
shorter side, as VTK's ResetCamera does) on the direction
(cos el sin az, -cos el cos az, sin el), view up = right x forward with
right = (cos az, sin az, 0), 30 degree view angle. VTK puts point data at
i * spacing; cuboid's voxel i covers [i, i + 1), so the image data's origin
is half a voxel, which makes the sample positions and box centre coincide.

Then it serves commands on stdin, answering with lines that start with
"@@ " (xvfb-run and VTK may print other lines):
    render AZ EL FRAMES THREADS [OUT.png]   one warm-up frame, then FRAMES
                                            timed frames; "@@ ok MS MS ..."
                                            (wall time of the window's
                                            Render(); the mapper's own
                                            time follows after "draw")
    quit
"""
import math
import sys
import time

from vtkmodules.vtkCommonCore import vtkObject
from vtkmodules.vtkIOImage import vtkImageReader, vtkPNGWriter
from vtkmodules.vtkRenderingCore import (vtkColorTransferFunction,
                                         vtkRenderer, vtkRenderWindow,
                                         vtkVolume, vtkVolumeProperty,
                                         vtkWindowToImageFilter)
from vtkmodules.vtkCommonDataModel import vtkPiecewiseFunction
from vtkmodules.vtkRenderingVolume import vtkFixedPointVolumeRayCastMapper
import vtkmodules.vtkRenderingOpenGL2  # noqa: F401  (the window's backend)
import vtkmodules.vtkRenderingVolumeOpenGL2  # noqa: F401  (the mapper's display helper)


def main(argv):
    args = list(argv[1:])
    spacing = (1.0, 1.0, 1.0)
    size = (512, 512)
    if "--spacing" in args:
        i = args.index("--spacing")
        spacing = tuple(float(v) for v in args[i + 1].split(","))
        del args[i:i + 2]
    if "--size" in args:
        i = args.index("--size")
        size = tuple(int(v) for v in args[i + 1].split("x"))
        del args[i:i + 2]
    blend = "composite"
    if "--blend" in args:
        i = args.index("--blend")
        blend = args[i + 1]
        del args[i:i + 2]
        if blend not in ("composite", "mip", "shaded"):
            sys.stderr.write("vtk_bench: --blend composite, mip or shaded\n")
            return 2
    if len(args) != 4:
        sys.stderr.write(__doc__)
        return 2
    path = args[0]
    dims = [int(v) for v in args[1:4]]
    vtkObject.GlobalWarningDisplayOff()

    reader = vtkImageReader()
    reader.SetFileName(path)
    reader.SetDataScalarTypeToUnsignedChar()
    reader.SetNumberOfScalarComponents(1)
    reader.SetFileDimensionality(3)
    reader.SetHeaderSize(0)
    reader.SetDataExtent(0, dims[0] - 1, 0, dims[1] - 1, 0, dims[2] - 1)
    reader.SetDataSpacing(*spacing)
    reader.SetDataOrigin(*(0.5 * s for s in spacing))
    # Row 0 of the file is y = 0, as in cuboid (by default the reader
    # flips y, reading files as images stored top row first).
    reader.FileLowerLeftOn()
    reader.Update()
    image = reader.GetOutput()

    colour = vtkColorTransferFunction()
    colour.AddRGBPoint(0.0, 0.0, 0.0, 0.0)
    colour.AddRGBPoint(255.0, 1.0, 1.0, 1.0)
    opacity = vtkPiecewiseFunction()
    opacity.AddPoint(0.0, 0.0)
    opacity.AddPoint(40.0, 0.0)
    opacity.AddPoint(255.0, 0.3)
    prop = vtkVolumeProperty()
    prop.SetColor(colour)
    prop.SetScalarOpacity(opacity)
    prop.SetInterpolationTypeToLinear()
    if blend == "shaded":
        # VTK 9.1's defaults, set anyway: cuboid's shading takes the same
        # (the renderer's automatic headlight, two-sided lighting on)
        prop.ShadeOn()
        prop.SetAmbient(0.1)
        prop.SetDiffuse(0.7)
        prop.SetSpecular(0.2)
        prop.SetSpecularPower(10.0)
    else:
        prop.ShadeOff()
    # Opacity is given per unit distance of one (smallest) voxel.
    prop.SetScalarOpacityUnitDistance(min(spacing))

    mapper = vtkFixedPointVolumeRayCastMapper()
    mapper.SetInputData(image)
    if blend == "mip":
        mapper.SetBlendModeToMaximumIntensity()
    else:
        mapper.SetBlendModeToComposite()
    mapper.AutoAdjustSampleDistancesOff()
    mapper.LockSampleDistanceToInputSpacingOff()
    mapper.SetSampleDistance(min(spacing))
    mapper.SetInteractiveSampleDistance(min(spacing))
    mapper.SetImageSampleDistance(1.0)
    mapper.SetMinimumImageSampleDistance(1.0)
    mapper.SetMaximumImageSampleDistance(1.0)

    volume = vtkVolume()
    volume.SetMapper(mapper)
    volume.SetProperty(prop)
    ren = vtkRenderer()
    ren.SetBackground(0.0, 0.0, 0.0)
    ren.AddVolume(volume)
    win = vtkRenderWindow()
    win.SetSize(*size)
    win.SetMultiSamples(0)
    win.AddRenderer(ren)
    win.SetDesiredUpdateRate(0.0)

    extent = [dims[a] * spacing[a] for a in range(3)]
    centre = [0.5 * e for e in extent]
    radius = math.sqrt(sum(0.25 * e * e for e in extent))
    fov = 30.0
    dist = radius / math.sin(math.radians(0.5 * fov))
    cam = ren.GetActiveCamera()
    cam.SetViewAngle(fov)
    if size[0] < size[1]:
        # cuboid's field of view spans the shorter side.
        cam.UseHorizontalViewAngleOn()

    def set_view(az_deg, el_deg):
        az, el = math.radians(az_deg), math.radians(el_deg)
        out = (math.cos(el) * math.sin(az), -math.cos(el) * math.cos(az),
               math.sin(el))
        right = (math.cos(az), math.sin(az), 0.0)
        fwd = tuple(-v for v in out)
        up = (right[1] * fwd[2] - right[2] * fwd[1],
              right[2] * fwd[0] - right[0] * fwd[2],
              right[0] * fwd[1] - right[1] * fwd[0])
        cam.SetFocalPoint(*centre)
        cam.SetPosition(*(centre[a] + dist * out[a] for a in range(3)))
        cam.SetViewUp(*up)
        ren.ResetCameraClippingRange()

    set_view(0.0, 0.0)
    win.Render()  # first frame: window, textures, the mapper's tables
    print("@@ ready vtk=%s" % __import__("vtkmodules.vtkCommonCore",
                                         fromlist=["vtkVersion"])
          .vtkVersion.GetVTKVersion(), flush=True)

    for line in sys.stdin:
        f = line.split()
        if not f:
            continue
        if f[0] == "quit":
            break
        if f[0] != "render" or len(f) not in (5, 6):
            print("@@ error bad command", flush=True)
            continue
        az, el, frames, threads = float(f[1]), float(f[2]), int(f[3]), int(f[4])
        mapper.SetNumberOfThreads(threads)
        if mapper.GetNumberOfThreads() != threads:
            print("@@ error the mapper runs %d threads, not %d" %
                  (mapper.GetNumberOfThreads(), threads), flush=True)
            continue
        set_view(az, el)
        wall, draw = [], []
        for i in range(frames + 1):
            t0 = time.perf_counter()
            win.Render()
            t = (time.perf_counter() - t0) * 1e3
            if i > 0:
                wall.append(t)
                draw.append(mapper.GetTimeToDraw() * 1e3)
        if len(f) == 6:
            grab = vtkWindowToImageFilter()
            grab.SetInput(win)
            grab.ReadFrontBufferOff()
            grab.Update()
            w = vtkPNGWriter()
            w.SetFileName(f[5])
            w.SetInputConnection(grab.GetOutputPort())
            w.Write()
        print("@@ ok " + " ".join("%.3f" % t for t in wall) + " draw " +
              " ".join("%.3f" % t for t in draw), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
