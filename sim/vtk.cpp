#include "sim/vtk.hpp"

#include <fmt/format.h>
#include <fmt/ostream.h>
#include <zlib.h>

#include <cmath>
#include <cstring>
#include <stdexcept>

namespace siloflux::sim::vtk {

namespace {

// An array in VTK's compressed appended form, header_type UInt64: the number of blocks, the
// block size, the size of the last block when it is partial (0 when it is full), each block's
// compressed size, then the blocks. 32 KiB blocks, as VTK's own writer uses.
class Appended {
  public:
    // Appends `bytes` and returns the array's offset into the appended data.
    std::size_t add(const void* bytes, std::size_t size) {
        const std::size_t offset = data_.size();
        constexpr std::size_t block = 32768;
        const std::size_t blocks = (size + block - 1) / block;
        std::vector<std::uint64_t> header{blocks, block, size % block};
        std::string compressed;
        const auto* p = static_cast<const Bytef*>(bytes);
        for (std::size_t b = 0; b < blocks; ++b) {
            const std::size_t n = std::min(block, size - b * block);
            uLongf out_size = compressBound(static_cast<uLong>(n));
            std::string buf(out_size, '\0');
            // The fastest level: a frame of a million grains is compressed in about a second.
            if (compress2(reinterpret_cast<Bytef*>(buf.data()), &out_size, p + b * block,
                          static_cast<uLong>(n), Z_BEST_SPEED) != Z_OK)
                throw std::runtime_error("vtk: zlib could not compress a frame");
            buf.resize(out_size);
            header.push_back(out_size);
            compressed += buf;
        }
        data_.append(reinterpret_cast<const char*>(header.data()),
                     header.size() * sizeof(std::uint64_t));
        data_ += compressed;
        return offset;
    }
    template <class T>
    std::size_t add(const std::vector<T>& v) {
        return add(v.data(), v.size() * sizeof(T));
    }
    const std::string& data() const { return data_; }

  private:
    std::string data_;
};

}  // namespace

void write_polydata(std::ostream& out, const std::vector<dem::Vec3>& x,
                    const std::vector<dem::Vec3>& v, const std::vector<double>& r,
                    const std::vector<std::int64_t>& id) {
    if (v.size() != x.size() || r.size() != x.size() || (!id.empty() && id.size() != x.size()))
        throw std::invalid_argument("vtk: positions, velocities, radii and ids differ in number");
    static_assert(sizeof(dem::Vec3) == 3 * sizeof(double), "Vec3 is three packed doubles");
    const std::size_t n = x.size();
    std::vector<std::int64_t> ids(id), connectivity(n), offsets(n);
    if (ids.empty())
        for (std::size_t i = 0; i < n; ++i) ids.push_back(static_cast<std::int64_t>(i) + 1);
    std::vector<double> speed(n);
    for (std::size_t i = 0; i < n; ++i) {
        speed[i] = std::sqrt(v[i].x * v[i].x + v[i].y * v[i].y + v[i].z * v[i].z);
        // One vertex cell a grain: its connectivity is its own index, its offset the next one.
        connectivity[i] = static_cast<std::int64_t>(i);
        offsets[i] = static_cast<std::int64_t>(i) + 1;
    }
    Appended a;
    const auto o_id = a.add(ids), o_r = a.add(r), o_v = a.add(v), o_s = a.add(speed),
               o_x = a.add(x), o_c = a.add(connectivity), o_o = a.add(offsets);
    fmt::print(
        out,
        "<?xml version=\"1.0\"?>\n"
        "<VTKFile type=\"PolyData\" version=\"1.0\" byte_order=\"LittleEndian\" "
        "header_type=\"UInt64\" compressor=\"vtkZLibDataCompressor\">\n"
        "  <PolyData>\n"
        "    <Piece NumberOfPoints=\"{0}\" NumberOfVerts=\"{0}\" NumberOfLines=\"0\" "
        "NumberOfStrips=\"0\" NumberOfPolys=\"0\">\n"
        "      <PointData Scalars=\"speed\" Vectors=\"velocity\">\n"
        "        <DataArray type=\"Int64\" Name=\"id\" format=\"appended\" offset=\"{1}\"/>\n"
        "        <DataArray type=\"Float64\" Name=\"radius\" format=\"appended\" "
        "offset=\"{2}\"/>\n"
        "        <DataArray type=\"Float64\" Name=\"velocity\" NumberOfComponents=\"3\" "
        "format=\"appended\" offset=\"{3}\"/>\n"
        "        <DataArray type=\"Float64\" Name=\"speed\" format=\"appended\" "
        "offset=\"{4}\"/>\n"
        "      </PointData>\n"
        "      <Points>\n"
        "        <DataArray type=\"Float64\" NumberOfComponents=\"3\" format=\"appended\" "
        "offset=\"{5}\"/>\n"
        "      </Points>\n"
        "      <Verts>\n"
        "        <DataArray type=\"Int64\" Name=\"connectivity\" format=\"appended\" "
        "offset=\"{6}\"/>\n"
        "        <DataArray type=\"Int64\" Name=\"offsets\" format=\"appended\" "
        "offset=\"{7}\"/>\n"
        "      </Verts>\n"
        "    </Piece>\n"
        "  </PolyData>\n"
        "  <AppendedData encoding=\"raw\">\n   _",
        n, o_id, o_r, o_v, o_s, o_x, o_c, o_o);
    out.write(a.data().data(), static_cast<std::streamsize>(a.data().size()));
    fmt::print(out, "\n  </AppendedData>\n</VTKFile>\n");
}

void write_silo(std::ostream& out, double R, double R_hole, double z_top, int segments) {
    if (!(R > 0) || !(R_hole >= 0 && R_hole < R) || !(z_top > 0) || segments < 3)
        throw std::invalid_argument("vtk: a silo needs R > 0, 0 <= R_hole < R, a top above 0");
    // Three rings of points: the wall's foot (at R, z = 0), its top (at R, z_top) and the
    // aperture's edge (at R_hole, z = 0).
    const int k = segments;
    std::string pts, conn, offs;
    for (int ring = 0; ring < 3; ++ring)
        for (int i = 0; i < k; ++i) {
            const double a = 2 * M_PI * i / k, rr = ring == 2 ? R_hole : R;
            pts += fmt::format("{} {} {}\n", rr * std::cos(a), rr * std::sin(a),
                               ring == 1 ? z_top : 0.0);
        }
    // The wall: a quad a segment between the foot and the top; the base: a quad a segment
    // between the aperture's edge and the foot.
    int offset = 0;
    for (int i = 0; i < k; ++i) {
        const int j = (i + 1) % k;
        conn += fmt::format("{} {} {} {}\n", i, j, k + j, k + i);
        offs += fmt::format("{}\n", offset += 4);
    }
    for (int i = 0; i < k; ++i) {
        const int j = (i + 1) % k;
        conn += fmt::format("{} {} {} {}\n", 2 * k + i, 2 * k + j, j, i);
        offs += fmt::format("{}\n", offset += 4);
    }
    fmt::print(out,
               "<?xml version=\"1.0\"?>\n"
               "<VTKFile type=\"PolyData\" version=\"1.0\" byte_order=\"LittleEndian\" "
               "header_type=\"UInt64\">\n"
               "  <PolyData>\n"
               "    <Piece NumberOfPoints=\"{}\" NumberOfVerts=\"0\" NumberOfLines=\"0\" "
               "NumberOfStrips=\"0\" NumberOfPolys=\"{}\">\n"
               "      <Points>\n"
               "        <DataArray type=\"Float64\" NumberOfComponents=\"3\" format=\"ascii\">\n"
               "{}        </DataArray>\n"
               "      </Points>\n"
               "      <Polys>\n"
               "        <DataArray type=\"Int64\" Name=\"connectivity\" format=\"ascii\">\n"
               "{}        </DataArray>\n"
               "        <DataArray type=\"Int64\" Name=\"offsets\" format=\"ascii\">\n"
               "{}        </DataArray>\n"
               "      </Polys>\n"
               "    </Piece>\n"
               "  </PolyData>\n"
               "</VTKFile>\n",
               3 * k, 2 * k, pts, conn, offs);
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
