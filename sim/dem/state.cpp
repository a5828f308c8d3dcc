// A silo's state as bytes (Silo::save_state, Silo::load_state): what a packing file holds.
#include <cstring>
#include <istream>
#include <ostream>
#include <sstream>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <vector>

#include "sim/dem/aperture_fields.hpp"
#include "sim/dem/silo.hpp"

namespace siloflux::sim::dem {

namespace {

// The layout's version: a change in what is saved makes older files refused, not misread. Layout
// 1 also held each grain's 1/m and 1/I, which follow from m and r: it is still read (packings and
// checkpoints made before), its two arrays skipped.
constexpr std::uint32_t state_layout = 2, state_layout_inverses = 1;
// The aperture fields' own layout.
constexpr std::uint32_t fields_layout = 1;

class Out {
  public:
    explicit Out(std::ostream& o) : o_(o) {}
    template <class T>
    void value(const T& v) {
        static_assert(std::is_trivially_copyable_v<T>);
        o_.write(reinterpret_cast<const char*>(&v), sizeof v);
    }
    template <class T>
    void array(const std::vector<T>& v) {
        value(static_cast<std::uint64_t>(v.size()));
        o_.write(reinterpret_cast<const char*>(v.data()),
                 static_cast<std::streamsize>(v.size() * sizeof(T)));
    }
    void text(const std::string& s) {
        value(static_cast<std::uint64_t>(s.size()));
        o_.write(s.data(), static_cast<std::streamsize>(s.size()));
    }

  private:
    std::ostream& o_;
};

class In {
  public:
    In(std::istream& i, std::size_t limit) : i_(i), limit_(limit) {}
    template <class T>
    void value(T& v) {
        static_assert(std::is_trivially_copyable_v<T>);
        read(&v, sizeof v);
    }
    template <class T>
    void array(std::vector<T>& v) {
        std::uint64_t n = 0;
        value(n);
        if (n > limit_) throw std::runtime_error("a saved array longer than the silo holds");
        v.resize(n);
        read(v.data(), n * sizeof(T));
    }
    void text(std::string& s) {
        std::uint64_t n = 0;
        value(n);
        if (n > 1U << 20) throw std::runtime_error("a saved text longer than any the DEM writes");
        s.resize(n);
        read(s.data(), n);
    }

  private:
    void read(void* p, std::size_t n) {
        if (!i_.read(static_cast<char*>(p), static_cast<std::streamsize>(n)))
            throw std::runtime_error("the saved state ends early");
    }
    std::istream& i_;
    std::size_t limit_;
};

}  // namespace

// Everything a later step reads (each_state_array, in the file's order): the grains (with their
// forces, as the next half kick uses them), the positions at the last neighbour build, the
// neighbour list with its shear histories, the wall histories, the cell grid; then the counters
// that time the next build and sort, and the random stream of the recycling. Not saved: the
// threads' plans, batches and timings, which the next build makes again and which change no
// result (silo.hpp).
namespace {

// The velocities and forces (Silo::motion_, Silo::load_: six doubles a grain side by side) are
// saved as six arrays each: the layout they had as arrays of their own.
template <class S, std::size_t K>
void save_fields(Out& o, const std::vector<S>& v, const std::array<double S::*, K>& fields) {
    std::vector<double> a(v.size());
    for (double S::*c : fields) {
        for (std::size_t g = 0; g < a.size(); ++g) a[g] = v[g].*c;
        o.array(a);
    }
}

template <class S, std::size_t K>
void load_fields(In& i, std::vector<S>& v, const std::array<double S::*, K>& fields) {
    std::vector<double> a;
    for (double S::*c : fields) {
        i.array(a);
        if (c == fields[0]) v.assign(a.size(), {});
        if (a.size() != v.size())
            throw std::runtime_error("the saved grains' arrays differ in length");
        for (std::size_t g = 0; g < a.size(); ++g) v[g].*c = a[g];
    }
}

}  // namespace

void Silo::save_state(std::ostream& out) {
    sync_cross_history();  // (the crossing pairs' histories back into the list)
    Out o(out);
    o.value(state_layout);
    each_state_array([&](auto& a, PerGrain) {
        using A = std::decay_t<decltype(a)>;
        if constexpr (std::is_same_v<A, std::vector<Motion>>)
            save_fields(o, a, motion_saved);
        else if constexpr (std::is_same_v<A, std::vector<Load>>)
            save_fields(o, a, load_saved);
        else
            o.array(a);
    });
    for (double v : {dt_, t_, mass_out_, cell_, gx0_, gy0_, gz0_}) o.value(v);
    for (long v : {steps_, particle_steps_, builds_, region_steps_, grains_out_, last_sort_})
        o.value(v);
    for (int v : {nx_, ny_, nz_}) o.value(v);
    for (bool v : {open_, forces_valid_, rebuild_, sorted_by_x_})
        o.value(static_cast<std::uint8_t>(v));
    std::ostringstream rng;
    rng << rng_;
    o.text(rng.str());
    if (!out) throw std::runtime_error("cannot write the silo's state");
}

void Silo::load_state(std::istream& in) {
    In i(in, static_cast<std::size_t>(SiloConfig::max_grains) * 64);
    std::uint32_t layout = 0;
    i.value(layout);
    if (layout != state_layout && layout != state_layout_inverses)
        throw std::runtime_error("the saved state is of another layout (" + std::to_string(layout) +
                                 ", this siloflux reads " + std::to_string(state_layout) + ")");
    each_state_array([&](auto& a, PerGrain) {
        using A = std::decay_t<decltype(a)>;
        if constexpr (std::is_same_v<A, std::vector<Motion>>) {
            load_fields(i, a, motion_saved);
        } else if constexpr (std::is_same_v<A, std::vector<Load>>) {
            load_fields(i, a, load_saved);
        } else {
            i.array(a);
            if constexpr (std::is_same_v<A, std::vector<double>>)
                if (layout == state_layout_inverses && &a == &m_) {  // (1/m and 1/I: skipped)
                    std::vector<double> skipped;
                    i.array(skipped);
                    i.array(skipped);
                }
        }
    });
    const std::size_t n = x_.size();
    each_state_array([n](const auto& a, PerGrain per) {
        if (elements(per) > 0 && per != PerGrain::one_if_sized && a.size() != elements(per) * n)
            throw std::runtime_error("the saved grains' arrays differ in length");
    });
    if ((!nb_start_.empty() && nb_start_.size() != n + 1) || nb_j_.size() != nb_xi_.size() ||
        (!nb_start_.empty() && nb_start_.back() != nb_j_.size()))
        throw std::runtime_error("the saved neighbour list does not fit the saved grains");
    for (int j : nb_j_)
        if (j < 0 || static_cast<std::size_t>(j) >= n)
            throw std::runtime_error("the saved neighbour list names a grain it does not have");
    double dt = 0;
    for (double* v : {&dt, &t_, &mass_out_, &cell_, &gx0_, &gy0_, &gz0_}) i.value(*v);
    if (dt != dt_) throw std::runtime_error("the saved state was stepped with another time step");
    for (long* v : {&steps_, &particle_steps_, &builds_, &region_steps_, &grains_out_, &last_sort_})
        i.value(*v);
    for (int* v : {&nx_, &ny_, &nz_}) i.value(*v);
    for (bool* v : {&open_, &forces_valid_, &rebuild_, &sorted_by_x_}) {
        std::uint8_t b = 0;
        i.value(b);
        *v = b != 0;
    }
    std::string rng;
    i.text(rng);
    std::istringstream r(rng);
    r >> rng_;
    if (!r) throw std::runtime_error("the saved random stream cannot be read");
    // The threads plan their ranges again at the next build.
    plan_build_ = -1;
    cross_xi_live_ = false;
    cross_.clear();
    batches_.clear();
}

void ApertureFields::save(std::ostream& out) const {
    Out o(out);
    o.value(fields_layout);
    o.value(static_cast<std::uint64_t>(snaps_.size()));
    for (const auto& s : snaps_) {
        for (double v : {s.t, s.phi, s.uphi, s.u_phase}) o.value(v);
        o.value(static_cast<std::uint8_t>(s.has_phase));
        o.array(s.bin_phi);
        o.array(s.bin_u);
    }
    if (!out) throw std::runtime_error("cannot write the aperture fields");
}

void ApertureFields::load(std::istream& in) {
    In i(in, 1U << 24);
    std::uint32_t layout = 0;
    i.value(layout);
    if (layout != fields_layout) throw std::runtime_error("the saved fields are of another layout");
    std::uint64_t n = 0;
    i.value(n);
    if (n > 1U << 24) throw std::runtime_error("more saved snapshots than a run takes");
    snaps_.assign(n, {});
    for (auto& s : snaps_) {
        for (double* v : {&s.t, &s.phi, &s.uphi, &s.u_phase}) i.value(*v);
        std::uint8_t b = 0;
        i.value(b);
        s.has_phase = b != 0;
        i.array(s.bin_phi);
        i.array(s.bin_u);
        if (s.bin_phi.size() != static_cast<std::size_t>(nbins_) ||
            s.bin_u.size() != static_cast<std::size_t>(nbins_))
            throw std::runtime_error("the saved fields are of another aperture or grain size");
    }
}

}  // namespace siloflux::sim::dem
