// The grains as ParaView reads them: VTK XML PolyData (.vtp), one file a frame, the .pvd
// collection that makes the frames a time series, and the silo's walls as a .vtp of their own.
// Written by hand from the documented format
// (https://docs.vtk.org/en/latest/design_documents/VTKFileFormats.html): Debian's VTK development
// package pulls some 180 packages for what is two short XML files and zlib's compress.
#pragma once

#include <cstdint>
#include <ostream>
#include <string>
#include <vector>

#include "sim/dem/contact.hpp"

namespace siloflux::sim::vtk {

// One frame: a point at each grain's centre (m) with one vertex cell each, and as point data
// "id" (the grain's number, the same in every frame, as LIGGGHTS' dump has it), "radius" (m),
// "velocity" (m/s, 3 components) and "speed" (m/s). Binary: every array appended raw and
// compressed with zlib (VTK's vtkZLibDataCompressor), doubles as they are, so that a reader
// gets back exactly what was written, at about a fifth of the text's size. The vectors are of
// one length (`id` may be empty: the grains numbered from 1 in their order).
void write_polydata(std::ostream& out, const std::vector<dem::Vec3>& x,
                    const std::vector<dem::Vec3>& v, const std::vector<double>& r,
                    const std::vector<std::int64_t>& id = {});

// The silo as surfaces: the cylinder's wall (radius R, from the base to z_top) and the base plate
// with its aperture (an annulus from the aperture's radius to R at z = 0), in m, each circle
// drawn as `segments` straight pieces. Open it in ParaView beside the grains' series.
void write_silo(std::ostream& out, double R, double R_hole, double z_top, int segments = 96);

struct Frame {
    double t_s = 0;
    std::string file;  // relative to the .pvd
};

// The collection: one DataSet a frame, its timestep the frame's time.
void write_collection(std::ostream& out, const std::vector<Frame>& frames);

}  // namespace siloflux::sim::vtk
