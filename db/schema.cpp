// The schema, as a list of migrations. Migration k brings a file from user_version k to k+1.
// Never edit a released migration: add a new one.
#include <array>
#include <string_view>

namespace siloflux::db::schema {

extern const std::array<std::string_view, 5> migrations;

const std::array<std::string_view, 5> migrations{
    // 0 -> 1: catalog, trial documents (start, samples, raw lines, events, stop), recorder
    // heartbeats, exclusions and analysis records.
    R"sql(
CREATE TABLE grains (
    id          INTEGER PRIMARY KEY,
    name        TEXT NOT NULL UNIQUE,
    material    TEXT,
    d_mm        REAL NOT NULL CHECK (d_mm > 0),
    d_std_mm    REAL CHECK (d_std_mm >= 0),
    rho_kg_m3   REAL CHECK (rho_kg_m3 > 0),
    phi_cyl     REAL CHECK (phi_cyl > 0 AND phi_cyl < 1)
);
CREATE TABLE apertures (
    id           INTEGER PRIMARY KEY,
    name         TEXT NOT NULL UNIQUE,
    D_mm         REAL NOT NULL CHECK (D_mm > 0),
    material     TEXT,
    thickness_mm REAL CHECK (thickness_mm > 0)
);
CREATE TABLE silos (
    id          INTEGER PRIMARY KEY,
    name        TEXT NOT NULL UNIQUE,
    diameter_mm REAL NOT NULL CHECK (diameter_mm > 0),
    material    TEXT
);
CREATE TABLE balances (
    id            INTEGER PRIMARY KEY,
    model         TEXT NOT NULL,
    serial        TEXT NOT NULL,
    capacity_g    REAL,
    readability_g REAL,
    UNIQUE (model, serial)
);
CREATE TABLE trials (
    id               INTEGER PRIMARY KEY,
    uid              TEXT NOT NULL UNIQUE,
    created_utc      TEXT NOT NULL,
    source           TEXT NOT NULL
                     CHECK (source IN ('bench','simulation','replay','liggghts','import')),
    grain_id         INTEGER REFERENCES grains(id),
    aperture_id      INTEGER REFERENCES apertures(id),
    silo_id          INTEGER REFERENCES silos(id),
    balance_id       INTEGER REFERENCES balances(id),
    fill_kg          REAL CHECK (fill_kg > 0),
    tare_g           REAL,
    drop_height_mm   REAL CHECK (drop_height_mm >= 0),
    operator         TEXT,
    notes            TEXT,
    temperature_c    REAL,
    humidity_pct     REAL CHECK (humidity_pct >= 0 AND humidity_pct <= 100),
    siloflux_version TEXT NOT NULL,
    command          TEXT,
    settings_json    TEXT,
    scenario_json    TEXT,
    seed             INTEGER,
    parent_trial_id  INTEGER REFERENCES trials(id)
);
CREATE TABLE samples (
    trial_id    INTEGER NOT NULL REFERENCES trials(id) ON DELETE CASCADE,
    seq         INTEGER NOT NULL,
    t_s         REAL NOT NULL,
    wall_unix_s REAL NOT NULL,
    value       REAL NOT NULL,
    unit        TEXT NOT NULL,
    stable      INTEGER NOT NULL,
    raw         TEXT NOT NULL,
    PRIMARY KEY (trial_id, seq)
) WITHOUT ROWID;
CREATE TABLE raw_lines (
    trial_id INTEGER NOT NULL REFERENCES trials(id) ON DELETE CASCADE,
    t_s      REAL NOT NULL,
    kind     TEXT NOT NULL,
    raw      TEXT NOT NULL
);
CREATE INDEX raw_lines_trial ON raw_lines(trial_id);
CREATE TABLE events (
    id       INTEGER PRIMARY KEY,
    trial_id INTEGER NOT NULL REFERENCES trials(id) ON DELETE CASCADE,
    t_s      REAL,
    kind     TEXT NOT NULL,
    note     TEXT,
    created_utc TEXT NOT NULL
);
CREATE INDEX events_trial ON events(trial_id);
CREATE TABLE trial_stops (
    trial_id       INTEGER PRIMARY KEY REFERENCES trials(id) ON DELETE CASCADE,
    stopped_utc    TEXT NOT NULL,
    status         TEXT NOT NULL
                   CHECK (status IN ('complete','aborted','failed','interrupted')),
    reason         TEXT,
    sample_count   INTEGER NOT NULL,
    bad_line_count INTEGER NOT NULL
);
CREATE TABLE recorders (
    trial_id         INTEGER PRIMARY KEY REFERENCES trials(id) ON DELETE CASCADE,
    pid              INTEGER NOT NULL,
    pid_start        TEXT NOT NULL,
    host             TEXT NOT NULL,
    heartbeat_unix_s REAL NOT NULL
);
CREATE TABLE exclusions (
    trial_id    INTEGER PRIMARY KEY REFERENCES trials(id) ON DELETE CASCADE,
    reason      TEXT NOT NULL,
    created_utc TEXT NOT NULL
);
CREATE TABLE analyses (
    id           INTEGER PRIMARY KEY,
    scope        TEXT NOT NULL CHECK (scope IN ('trial','campaign')),
    trial_id     INTEGER REFERENCES trials(id) ON DELETE CASCADE,
    method       TEXT NOT NULL,
    version      TEXT NOT NULL,
    params_json  TEXT NOT NULL,
    results_json TEXT NOT NULL,
    created_utc  TEXT NOT NULL
);
CREATE INDEX analyses_trial ON analyses(trial_id);
)sql",
    // 1 -> 2: the lab's plan of grain x aperture pairs and how many good trials each needs.
    R"sql(
CREATE TABLE plan (
    grain_id    INTEGER NOT NULL REFERENCES grains(id),
    aperture_id INTEGER NOT NULL REFERENCES apertures(id),
    repeats     INTEGER NOT NULL CHECK (repeats >= 1),
    PRIMARY KEY (grain_id, aperture_id)
);
)sql",
    // 2 -> 3: what a copy of a trial copies (a replay, a reparse, an import of a siloflux export),
    // the original's uid, and the copy's clock (a replay played faster and recorded again
    // compresses time); the trials deleted, so that their ids are never given again.
    R"sql(
ALTER TABLE trials ADD COLUMN copy_kind TEXT CHECK (copy_kind IN ('replay','reparse','import'));
ALTER TABLE trials ADD COLUMN copy_of_uid TEXT;
ALTER TABLE trials ADD COLUMN time_scale REAL CHECK (time_scale > 0);
CREATE INDEX trials_copy_of ON trials(copy_of_uid);
CREATE TABLE deleted_trials (
    id          INTEGER PRIMARY KEY,
    uid         TEXT NOT NULL,
    deleted_utc TEXT NOT NULL
);
)sql",
    // 3 -> 4: pictures stored with a trial (a simulated run's slices through the axis), shown
    // on the dashboard's trial page.
    R"sql(
CREATE TABLE trial_pictures (
    trial_id    INTEGER NOT NULL REFERENCES trials(id) ON DELETE CASCADE,
    name        TEXT NOT NULL CHECK (name GLOB '[a-z0-9]*' AND name NOT GLOB '*[^a-z0-9_-]*'),
    caption     TEXT NOT NULL,
    t_s         REAL,
    mime        TEXT NOT NULL CHECK (mime IN ('image/png')),
    width_px    INTEGER NOT NULL CHECK (width_px > 0),
    height_px   INTEGER NOT NULL CHECK (height_px > 0),
    data        BLOB NOT NULL,
    created_utc TEXT NOT NULL,
    PRIMARY KEY (trial_id, name)
);
)sql",
    // 4 -> 5: where an import's bytes came from (their SHA-256: the same file is imported once)
    // and what made a copy (the file, its format, the command, when), apart from the documents
    // a copy keeps whole.
    R"sql(
ALTER TABLE trials ADD COLUMN source_digest TEXT;
ALTER TABLE trials ADD COLUMN copy_json TEXT;
CREATE INDEX trials_source_digest ON trials(source_digest);
)sql",
};

}  // namespace siloflux::db::schema
