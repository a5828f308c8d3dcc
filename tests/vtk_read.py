#!/usr/bin/env python3
"""Reads a ParaView time series, a .pvd collection and its .vtp frames, with VTK's own XML
reader (Debian's python3-vtk9), and prints as JSON what the tests compare with the run: an
independent reader of siloflux's VTK writer (sim/vtk.cpp).

    vtk_read.py COLLECTION.pvd [--values]    # each frame: time, counts, ranges (and every value)
    vtk_read.py FRAME.vtp [--values]         # one frame

Exit status 3 when VTK's Python module is missing (the test then shows as skipped)."""
import json
import os
import sys
import xml.etree.ElementTree as ET

try:
    import vtk
except ImportError as e:
    print(f"vtk_read: no VTK for Python here ({e}); scripts/setup.sh installs python3-vtk9",
          file=sys.stderr)
    sys.exit(3)


def array(data, name):
    a = data.GetArray(name)
    if a is None:
        return None
    k = a.GetNumberOfComponents()
    return [list(a.GetTuple(i)) if k > 1 else a.GetTuple(i)[0] for i in range(a.GetNumberOfTuples())]


def frame(path, values):
    r = vtk.vtkXMLPolyDataReader()
    r.SetFileName(path)
    r.Update()
    if r.GetErrorCode() != 0 or r.GetOutput() is None:
        raise SystemExit(f"vtk_read: VTK cannot read {path}")
    pd = r.GetOutput()
    n = pd.GetNumberOfPoints()
    pts = [list(pd.GetPoint(i)) for i in range(n)]
    radius = array(pd.GetPointData(), "radius")
    velocity = array(pd.GetPointData(), "velocity") or array(pd.GetPointData(), "v")
    speed = array(pd.GetPointData(), "speed")
    ids = array(pd.GetPointData(), "id")
    out = {
        "file": os.path.basename(path),
        "points": n,
        "verts": pd.GetNumberOfVerts(),
        "polys": pd.GetNumberOfPolys(),
        "arrays": sorted(pd.GetPointData().GetArrayName(i)
                         for i in range(pd.GetPointData().GetNumberOfArrays())),
    }
    if n:
        out["bounds"] = list(pd.GetBounds())
        out["max_rho_plus_r"] = max((p[0] ** 2 + p[1] ** 2) ** 0.5 + (radius[i] if radius else 0)
                                    for i, p in enumerate(pts))
        if radius:
            out["radius_range"] = [min(radius), max(radius)]
        if velocity and speed:
            out["max_speed_error"] = max(abs(s - sum(c * c for c in v) ** 0.5)
                                         for s, v in zip(speed, velocity))
    if values:
        out.update({"x": pts, "radius": radius, "velocity": velocity, "speed": speed,
                    "id": [int(i) for i in ids] if ids else None})
    elif ids:
        out["id"] = [int(i) for i in ids]
    return out


def main():
    args = [a for a in sys.argv[1:] if a != "--values"]
    values = "--values" in sys.argv[1:]
    if len(args) != 1:
        raise SystemExit(__doc__)
    path = args[0]
    if path.endswith(".vtp"):
        print(json.dumps(frame(path, values)))
        return
    root = ET.parse(path).getroot()
    if root.tag != "VTKFile" or root.get("type") != "Collection":
        raise SystemExit(f"vtk_read: {path} is not a VTK collection")
    frames = []
    for ds in root.iter("DataSet"):
        f = frame(os.path.join(os.path.dirname(path), ds.get("file")), values)
        f["t"] = float(ds.get("timestep"))
        frames.append(f)
    print(json.dumps({"frames": frames}))


main()
