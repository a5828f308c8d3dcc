#include "daq/uart.hpp"

#include <fmt/format.h>

#include <bit>
#include <cstdint>

namespace siloflux::daq {

std::string LineFormat::frame() const {
    const char p = parity == Parity::none ? 'N' : parity == Parity::odd ? 'O' : 'E';
    return fmt::format("{}{}{}", data_bits, p, stop_bits);
}

std::string LineFormat::to_string() const { return fmt::format("{} {}", baud, frame()); }

std::string LineFormat::flags() const {
    const LineFormat d;
    std::string out;
    auto add = [&](const std::string& f) { out += (out.empty() ? "" : " ") + f; };
    if (baud != d.baud) add(fmt::format("--baud {}", baud));
    if (parity != d.parity) add(parity == Parity::odd ? "--parity odd" : "--parity even");
    if (data_bits != d.data_bits) add(fmt::format("--data-bits {}", data_bits));
    if (stop_bits != d.stop_bits) add(fmt::format("--stop-bits {}", stop_bits));
    return out;
}

namespace {

bool odd_ones(unsigned v) { return (std::popcount(v) & 1U) != 0; }

// The parity bit that makes the frame's count of ones even (even parity) or odd (odd parity).
unsigned parity_bit(unsigned data, Parity p) {
    const bool odd = odd_ones(data);
    return p == Parity::even ? (odd ? 1U : 0U) : (odd ? 0U : 1U);
}

}  // namespace

std::string uart_transfer(std::string_view bytes, const LineFormat& tx, const LineFormat& rx) {
    const unsigned tx_mask = (1U << tx.data_bits) - 1U, rx_mask = (1U << rx.data_bits) - 1U;
    // A receiver checks only the first stop bit: the stop bits alone never garble a line.
    if (tx.baud == rx.baud && tx.data_bits == rx.data_bits && tx.parity == rx.parity) {
        std::string out(bytes);
        for (auto& c : out)
            c = static_cast<char>(static_cast<unsigned char>(c) & tx_mask & rx_mask);
        return out;
    }
    // The bits on the wire: 0 is a space (the start bit), 1 a mark (idle and stop bits).
    std::vector<std::uint8_t> wire;
    wire.reserve(bytes.size() * 12);
    for (unsigned char c : bytes) {
        const unsigned data = c & tx_mask;
        wire.push_back(0);
        for (unsigned b = 0; b < tx.data_bits; ++b) wire.push_back((data >> b) & 1U);
        if (tx.parity != Parity::none)
            wire.push_back(static_cast<std::uint8_t>(parity_bit(data, tx.parity)));
        for (unsigned s = 0; s < tx.stop_bits; ++s) wire.push_back(1);
    }
    // Time in units of 1 / (2 · tx baud · rx baud) s: a sent bit lasts 2 · rx.baud units, half a
    // received bit tx.baud units, so every instant below is a whole number.
    const std::uint64_t sent_bit = 2ULL * rx.baud, half_rx = tx.baud;
    const auto n = static_cast<std::uint64_t>(wire.size());
    auto level = [&](std::uint64_t t) -> unsigned {
        const std::uint64_t k = t / sent_bit;
        return k < n ? wire[k] : 1U;
    };
    std::string out;
    std::uint64_t t = 0;  // the receiver is ready for a start bit from here
    const unsigned frame_bits = rx.data_bits + (rx.parity != Parity::none ? 1U : 0U);
    for (;;) {
        // The start bit: the line low at t, or the next sent bit that is low.
        std::uint64_t start = t;
        if (level(t) != 0) {
            std::uint64_t k = t / sent_bit + 1;
            while (k < n && wire[k] != 0) ++k;
            if (k >= n) break;
            start = k * sent_bit;
        }
        if (level(start + half_rx) != 0) {  // a glitch shorter than half a bit: no start
            t = start + half_rx;
            continue;
        }
        unsigned data = 0, ones = 0;
        for (unsigned j = 1; j <= frame_bits; ++j) {
            const unsigned b = level(start + (2ULL * j + 1) * half_rx);
            if (j <= rx.data_bits) data |= b << (j - 1);
            ones += b;  // the data bits and the parity bit
        }
        const std::uint64_t stop_at = start + (2ULL * (frame_bits + 1) + 1) * half_rx;
        bool error = level(stop_at) != 1U;  // a framing error (a break is one too)
        if (rx.parity == Parity::even) error = error || (ones & 1U) != 0;
        if (rx.parity == Parity::odd) error = error || (ones & 1U) == 0;
        if (!error)
            out.push_back(static_cast<char>(data & rx_mask));
        else if (rx.parity != Parity::none)
            out.push_back('\0');  // INPCK without PARMRK: the byte arrives as NUL
        // (parity off: IGNPAR drops it)
        t = stop_at;
    }
    return out;
}

const std::vector<unsigned>& explorer_bauds() {
    static const std::vector<unsigned> b{1200, 2400, 4800, 9600, 19200, 38400};
    return b;
}

const std::vector<LineFormat>& explorer_frames() {
    static const std::vector<LineFormat> f{
        {0, 8, Parity::none, 1}, {0, 7, Parity::even, 1}, {0, 7, Parity::odd, 1},
        {0, 8, Parity::even, 1}, {0, 8, Parity::odd, 1},  {0, 7, Parity::none, 2},
    };
    return f;
}

}  // namespace siloflux::daq
