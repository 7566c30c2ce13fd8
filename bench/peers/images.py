"""Image checks for the peers benchmark: do the renderers show the same
thing? Reads PNGs with VTK (the system python has no numpy or PIL)."""
from vtkmodules.vtkFiltersCore import vtkImageAppend
from vtkmodules.vtkIOImage import vtkPNGReader, vtkPNGWriter
from vtkmodules.vtkImagingCore import vtkImageExtractComponents


def _grey(path):
    r = vtkPNGReader()
    r.SetFileName(path)
    e = vtkImageExtractComponents()
    e.SetInputConnection(r.GetOutputPort())
    e.SetComponents(0)  # every image here is grey: R = G = B
    e.Update()
    return e.GetOutput()


def mean_abs_diff(a_path, b_path):
    """Mean absolute difference of two same-size grey images, 0..255."""
    a = _grey(a_path).GetPointData().GetScalars()
    b = _grey(b_path).GetPointData().GetScalars()
    n = a.GetNumberOfTuples()
    if b.GetNumberOfTuples() != n:
        return float("nan")
    return sum(abs(a.GetValue(i) - b.GetValue(i)) for i in range(n)) / n


def montage(out_path, paths):
    """The images side by side, left to right."""
    app = vtkImageAppend()
    app.SetAppendAxis(0)
    for p in paths:
        app.AddInputData(_grey(p))
    w = vtkPNGWriter()
    w.SetFileName(out_path)
    w.SetInputConnection(app.GetOutputPort())
    w.Write()
