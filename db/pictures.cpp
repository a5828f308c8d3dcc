#include "db/pictures.hpp"

#include <SQLiteCpp/Database.h>
#include <SQLiteCpp/Statement.h>
#include <SQLiteCpp/Transaction.h>
#include <fmt/format.h>

#include <algorithm>
#include <array>

namespace siloflux::db {

namespace {

bool good_name(const std::string& n) {
    auto ok = [](char c) { return (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9'); };
    return !n.empty() && n.size() <= 64 && ok(n[0]) &&
           std::all_of(n.begin(), n.end(), [&](char c) { return ok(c) || c == '_' || c == '-'; });
}

std::uint32_t big_endian(const std::string& s, std::size_t at) {
    std::uint32_t v = 0;
    for (std::size_t i = 0; i < 4; ++i) v = (v << 8U) | static_cast<unsigned char>(s[at + i]);
    return v;
}

// A PNG's width and height from its first chunk, IHDR (the PNG specification, 11.2.2: the
// 8-byte signature, the chunk's length and type, then width and height as 4-byte big-endian
// numbers); nullopt for bytes that do not start as a PNG does.
std::optional<std::pair<int, int>> png_size(const std::string& s) {
    static constexpr std::array<unsigned char, 8> signature = {0x89, 'P',  'N',  'G',
                                                               '\r', '\n', 0x1a, '\n'};
    if (s.size() < 33) return std::nullopt;
    for (std::size_t i = 0; i < signature.size(); ++i)
        if (static_cast<unsigned char>(s[i]) != signature[i]) return std::nullopt;
    if (s.compare(12, 4, "IHDR") != 0) return std::nullopt;
    const auto w = big_endian(s, 16), h = big_endian(s, 20);
    if (w == 0 || h == 0 || w > 100000 || h > 100000) return std::nullopt;
    return std::pair{static_cast<int>(w), static_cast<int>(h)};
}

TrialPicture read_row(SQLite::Statement& q, bool with_bytes) {
    TrialPicture p;
    p.name = q.getColumn(0).getString();
    p.caption = q.getColumn(1).getString();
    if (!q.getColumn(2).isNull()) p.t_s = q.getColumn(2).getDouble();
    p.width_px = q.getColumn(3).getInt();
    p.height_px = q.getColumn(4).getInt();
    p.created_utc = q.getColumn(5).getString();
    if (with_bytes) {
        const auto c = q.getColumn(6);
        p.png.assign(static_cast<const char*>(c.getBlob()), static_cast<std::size_t>(c.getBytes()));
    }
    return p;
}

}  // namespace

void store_trial_pictures(Database& db, std::int64_t trial_id,
                          const std::vector<TrialPicture>& pictures) {
    SQLite::Transaction tx(db.sql(), SQLite::TransactionBehavior::IMMEDIATE);
    SQLite::Statement trial(db.sql(), "SELECT count(*) FROM trials WHERE id = ?");
    trial.bind(1, trial_id);
    trial.executeStep();
    if (trial.getColumn(0).getInt() == 0) throw NotFound(fmt::format("no trial {}", trial_id));
    SQLite::Statement there(db.sql(),
                            "SELECT count(*) FROM trial_pictures WHERE trial_id = ? AND name = ?");
    SQLite::Statement ins(db.sql(),
                          "INSERT INTO trial_pictures (trial_id, name, caption, t_s, mime, "
                          "width_px, height_px, data, created_utc) VALUES (?,?,?,?,?,?,?,?,?)");
    const std::string now = utc_now_iso();
    for (const auto& p : pictures) {
        if (!good_name(p.name))
            throw BadInput(
                fmt::format("a picture's name must be 1 to 64 of a-z, 0-9, _ and - "
                            "(starting with a letter or digit), not '{}'",
                            p.name));
        const auto size = png_size(p.png);
        if (!size)
            throw BadInput(fmt::format("picture {} of trial {} is not a PNG ({} bytes)", p.name,
                                       trial_id, p.png.size()));
        there.bind(1, trial_id);
        there.bind(2, p.name);
        there.executeStep();
        const bool dup = there.getColumn(0).getInt() > 0;
        there.reset();
        if (dup)
            throw BadInput(
                fmt::format("trial {} already has a picture named {}", trial_id, p.name));
        ins.bind(1, trial_id);
        ins.bind(2, p.name);
        ins.bind(3, p.caption);
        if (p.t_s)
            ins.bind(4, *p.t_s);
        else
            ins.bind(4);
        ins.bind(5, "image/png");
        ins.bind(6, size->first);
        ins.bind(7, size->second);
        ins.bind(8, p.png.data(), static_cast<int>(p.png.size()));
        ins.bind(9, p.created_utc.empty() ? now : p.created_utc);
        ins.exec();
        ins.reset();
    }
    tx.commit();
}

std::vector<TrialPicture> list_trial_pictures(const Database& db, std::int64_t trial_id) {
    SQLite::Statement q(db.sql(),
                        "SELECT name, caption, t_s, width_px, height_px, created_utc FROM "
                        "trial_pictures "
                        "WHERE trial_id = ? ORDER BY rowid");
    q.bind(1, trial_id);
    std::vector<TrialPicture> out;
    while (q.executeStep()) out.push_back(read_row(q, false));
    return out;
}

std::optional<TrialPicture> load_trial_picture(const Database& db, std::int64_t trial_id,
                                               const std::string& name) {
    SQLite::Statement q(db.sql(),
                        "SELECT name, caption, t_s, width_px, height_px, created_utc, data FROM "
                        "trial_pictures "
                        "WHERE trial_id = ? AND name = ?");
    q.bind(1, trial_id);
    q.bind(2, name);
    if (!q.executeStep()) return std::nullopt;
    return read_row(q, true);
}

std::int64_t trial_pictures_bytes(const Database& db, std::int64_t trial_id) {
    SQLite::Statement q(db.sql(),
                        "SELECT coalesce(sum(length(data)), 0) FROM trial_pictures WHERE "
                        "trial_id = ?");
    q.bind(1, trial_id);
    q.executeStep();
    return q.getColumn(0).getInt64();
}

}  // namespace siloflux::db
