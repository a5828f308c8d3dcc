#include "sim/vtk.hpp"

#include <fmt/format.h>
#include <fmt/ostream.h>

#include <cmath>
#include <stdexcept>

namespace siloflux::sim::vtk {

void write_polydata(std::ostream& out, const std::vector<dem::Vec3>& x,
                    const std::vector<dem::Vec3>& v, const std::vector<double>& r) {
    if (v.size() != x.size() || r.size() != x.size())
        throw std::invalid_argument("vtk: positions, velocities and radii differ in number");
    const std::size_t n = x.size();
    // Written a block at a time: a frame of a million grains is about 100 MB of text.
    fmt::memory_buffer b;
    auto flush = [&] {
        if (b.size() > (1U << 20)) {
            out.write(b.data(), static_cast<std::streamsize>(b.size()));
            b.clear();
        }
    };
    fmt::format_to(std::back_inserter(b),
                   "<?xml version=\"1.0\"?>\n"
                   "<VTKFile type=\"PolyData\" version=\"1.0\" byte_order=\"LittleEndian\" "
                   "header_type=\"UInt64\">\n"
                   "  <PolyData>\n"
                   "    <Piece NumberOfPoints=\"{}\" NumberOfVerts=\"{}\" NumberOfLines=\"0\" "
                   "NumberOfStrips=\"0\" NumberOfPolys=\"0\">\n"
                   "      <PointData Scalars=\"speed\" Vectors=\"velocity\">\n"
                   "        <DataArray type=\"Float64\" Name=\"radius\" format=\"ascii\">\n",
                   n, n);
    for (double ri : r) {
        fmt::format_to(std::back_inserter(b), "{}\n", ri);
        flush();
    }
    fmt::format_to(std::back_inserter(b),
                   "        </DataArray>\n"
                   "        <DataArray type=\"Float64\" Name=\"velocity\" "
                   "NumberOfComponents=\"3\" format=\"ascii\">\n");
    for (const auto& vi : v) {
        fmt::format_to(std::back_inserter(b), "{} {} {}\n", vi.x, vi.y, vi.z);
        flush();
    }
    fmt::format_to(std::back_inserter(b),
                   "        </DataArray>\n"
                   "        <DataArray type=\"Float64\" Name=\"speed\" format=\"ascii\">\n");
    for (const auto& vi : v) {
        fmt::format_to(std::back_inserter(b), "{}\n",
                       std::sqrt(vi.x * vi.x + vi.y * vi.y + vi.z * vi.z));
        flush();
    }
    fmt::format_to(std::back_inserter(b),
                   "        </DataArray>\n"
                   "      </PointData>\n"
                   "      <Points>\n"
                   "        <DataArray type=\"Float64\" NumberOfComponents=\"3\" "
                   "format=\"ascii\">\n");
    for (const auto& xi : x) {
        fmt::format_to(std::back_inserter(b), "{} {} {}\n", xi.x, xi.y, xi.z);
        flush();
    }
    // One vertex cell a grain: its connectivity is its own index, its offset the next one.
    fmt::format_to(std::back_inserter(b),
                   "        </DataArray>\n"
                   "      </Points>\n"
                   "      <Verts>\n"
                   "        <DataArray type=\"Int64\" Name=\"connectivity\" format=\"ascii\">\n");
    for (std::size_t i = 0; i < n; ++i) {
        fmt::format_to(std::back_inserter(b), "{}\n", i);
        flush();
    }
    fmt::format_to(std::back_inserter(b),
                   "        </DataArray>\n"
                   "        <DataArray type=\"Int64\" Name=\"offsets\" format=\"ascii\">\n");
    for (std::size_t i = 1; i <= n; ++i) {
        fmt::format_to(std::back_inserter(b), "{}\n", i);
        flush();
    }
    fmt::format_to(std::back_inserter(b),
                   "        </DataArray>\n"
                   "      </Verts>\n"
                   "    </Piece>\n"
                   "  </PolyData>\n"
                   "</VTKFile>\n");
    out.write(b.data(), static_cast<std::streamsize>(b.size()));
}

void write_collection(std::ostream& out, const std::vector<Frame>& frames) {
    fmt::print(out,
               "<?xml version=\"1.0\"?>\n"
               "<VTKFile type=\"Collection\" version=\"1.0\" byte_order=\"LittleEndian\">\n"
               "  <Collection>\n");
    for (const auto& f : frames)
        fmt::print(out, "    <DataSet timestep=\"{}\" group=\"\" part=\"0\" file=\"{}\"/>\n", f.t_s,
                   f.file);
    fmt::print(out, "  </Collection>\n</VTKFile>\n");
}

}  // namespace siloflux::sim::vtk
