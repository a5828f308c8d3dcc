#pragma once
// db/'s own helpers for binding and reading optional values (not part of the room's interface).
#include <SQLiteCpp/Statement.h>

#include <optional>

namespace siloflux::db::detail {

// Binds *v, or NULL when v is empty.
template <class T>
void bind_opt(SQLite::Statement& st, int i, const std::optional<T>& v) {
    if (v)
        st.bind(i, *v);
    else
        st.bind(i);
}

// Column c as a double, or nothing when it is NULL.
inline std::optional<double> column_opt(SQLite::Statement& q, int c) {
    if (q.getColumn(c).isNull()) return std::nullopt;
    return q.getColumn(c).getDouble();
}

}  // namespace siloflux::db::detail
