// The grains as ParaView reads them: VTK XML PolyData (.vtp), one file a frame, and the .pvd
// collection that makes the frames a time series. Written by hand from the documented format
// (https://docs.vtk.org/en/latest/design_documents/VTKFileFormats.html): Debian's VTK development
// package pulls some 180 packages for what is two short XML files.
#pragma once

#include <ostream>
#include <string>
#include <vector>

#include "sim/dem/contact.hpp"

namespace siloflux::sim::vtk {

// One frame: a point at each grain's centre (m) with one vertex cell each, and as point data
// "radius" (m), "velocity" (m/s, 3 components) and "speed" (m/s). ASCII, doubles to 17 digits,
// so that a reader gets back exactly what was written. The three vectors are of one length.
void write_polydata(std::ostream& out, const std::vector<dem::Vec3>& x,
                    const std::vector<dem::Vec3>& v, const std::vector<double>& r);

struct Frame {
    double t_s = 0;
    std::string file;  // relative to the .pvd
};

// The collection: one DataSet a frame, its timestep the frame's time.
void write_collection(std::ostream& out, const std::vector<Frame>& frames);

}  // namespace siloflux::sim::vtk
