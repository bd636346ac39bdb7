-- Superseded results (`wvbi retry --from-worker NAME`, docs/farm.md "Superseding a worker's results").
-- When the results sent under a credential can no longer be trusted, the coordinator moves each of them
-- from `results` into `superseded_results`, where it is kept for audit and never deleted, and runs its
-- job again; its chain's ladder reopens from its lowest superseded rung. `request_id` is the request
-- that superseded it, `credential` the name its worker registered with, `superseded_ms` when (ms since
-- the Unix epoch), `reported_ms` when it had been reported; the other columns are those of `results`.
-- A job can have several superseded results over time, and at most one current result.
CREATE TABLE superseded_results (
    id              INTEGER PRIMARY KEY,
    job_id          INTEGER NOT NULL REFERENCES jobs (id),
    request_id      INTEGER NOT NULL,
    credential      TEXT    NOT NULL,
    superseded_ms   INTEGER NOT NULL,
    attempt         INTEGER NOT NULL,
    eta_o           REAL, eta_o_t_s REAL, eta_o_x_m REAL,
    eta_s           REAL, eta_s_t_s REAL, eta_s_x_m REAL,
    eta_y           REAL, eta_y_t_s REAL, eta_y_x_m REAL,
    eta_g           REAL, eta_g_t_s REAL, eta_g_x_m REAL,
    governing       TEXT,
    steps           INTEGER NOT NULL,
    solver_version  TEXT    NOT NULL,
    worker_id       INTEGER NOT NULL,
    wall_time_ms    INTEGER NOT NULL,
    wind_seed       INTEGER NOT NULL,
    road_seed       INTEGER NOT NULL,
    reported_ms     INTEGER NOT NULL,
    deck_eta_o      REAL, deck_eta_o_t_s REAL, deck_eta_o_x_m REAL,
    deck_eta_s      REAL, deck_eta_s_t_s REAL, deck_eta_s_x_m REAL,
    deck_eta_y      REAL, deck_eta_y_t_s REAL, deck_eta_y_x_m REAL,
    deck_eta_g      REAL, deck_eta_g_t_s REAL, deck_eta_g_x_m REAL,
    deck_governing  TEXT
);
CREATE INDEX superseded_results_by_job ON superseded_results (job_id);

-- Requests gain an argument (the credential of `supersede_credential`) and the new kind. SQLite cannot
-- change a CHECK constraint in place, so the table is rebuilt with its rows and ids.
CREATE TABLE requests_v6 (
    id          INTEGER PRIMARY KEY,
    kind        TEXT    NOT NULL CHECK (kind IN ('retry_failed', 'supersede_credential')),
    argument    TEXT,
    created_ms  INTEGER NOT NULL,
    done_ms     INTEGER,
    outcome     TEXT
);
INSERT INTO requests_v6 (id, kind, argument, created_ms, done_ms, outcome)
    SELECT id, kind, NULL, created_ms, done_ms, outcome FROM requests;
DROP TABLE requests;
ALTER TABLE requests_v6 RENAME TO requests;
