-- The wvbi campaign store (DESIGN.md §3). One database holds one campaign. Documented for users in
-- docs/store.md. Ids start at 1 and are dense: rows are only ever appended (an extended campaign adds
-- scenarios, chains, speeds and jobs; nothing is deleted).

-- Every version of the campaign's inputs that was applied: the first creates the campaign, later ones
-- only extend its matrix. `bundle` is the campaign file and every file it refers to, as JSON
-- ({"campaign": {"name", "text"}, "bridge": {...}, "tables": [[name, text], ...]}); `hash` is its
-- SHA-256 (hex), which workers fetch it by.
CREATE TABLE campaign_specs (
    version      INTEGER PRIMARY KEY,
    name         TEXT    NOT NULL,
    hash         TEXT    NOT NULL UNIQUE,
    bundle       TEXT    NOT NULL,
    applied_ms   INTEGER NOT NULL
);

-- Cells of the campaign matrix (β, lane, U_3s, vehicle). `wind_group_mdeg` is the angle the wind
-- records are generated for (β, or 180° − β when records are shared, paper §3.5); `records` is the
-- scenario's record quota.
CREATE TABLE scenarios (
    id               INTEGER PRIMARY KEY,
    beta_deg         REAL    NOT NULL,
    lane             INTEGER NOT NULL,
    u3s_m_s          REAL    NOT NULL,
    vehicle          TEXT    NOT NULL,
    wind_group_mdeg  INTEGER NOT NULL,
    mirrored         INTEGER NOT NULL,
    track_mm         INTEGER NOT NULL,
    records          INTEGER NOT NULL,
    UNIQUE (lane, beta_deg, u3s_m_s, vehicle)
);

-- Ladder chains: one (scenario, record) with its speed ladder.
CREATE TABLE chains (
    id           INTEGER PRIMARY KEY,
    scenario_id  INTEGER NOT NULL REFERENCES scenarios (id),
    record       INTEGER NOT NULL,
    wind_seed    INTEGER NOT NULL,
    road_seed    INTEGER NOT NULL,
    UNIQUE (scenario_id, record)
);

-- The speeds of the ladder, ascending by value (`idx` is the rung once sorted; it can change when a
-- campaign is extended with speeds in between, the id never does).
CREATE TABLE speeds (
    id        INTEGER PRIMARY KEY,
    value     REAL    NOT NULL,
    unit      TEXT    NOT NULL,
    m_s       REAL    NOT NULL,
    kmh       REAL    NOT NULL,
    UNIQUE (unit, value)
);

-- Jobs: one simulation (chain, speed). state: waiting (its ladder has not reached it), ready, leased,
-- done, skipped (its ladder stopped below it), failed (parked after max attempts, with last_error).
CREATE TABLE jobs (
    id                 INTEGER PRIMARY KEY,
    chain_id           INTEGER NOT NULL REFERENCES chains (id),
    speed_id           INTEGER NOT NULL REFERENCES speeds (id),
    state              TEXT    NOT NULL DEFAULT 'waiting'
        CHECK (state IN ('waiting', 'ready', 'leased', 'done', 'skipped', 'failed')),
    attempts           INTEGER NOT NULL DEFAULT 0,
    lease_owner        INTEGER,
    lease_deadline_ms  INTEGER,
    last_error         TEXT,
    updated_ms         INTEGER NOT NULL DEFAULT 0,
    UNIQUE (chain_id, speed_id)
);

-- Results: exactly one per finished job. η maxima with the time (s from the start of the simulation)
-- and the vehicle position (m from the start of the deck) where they happened; `governing` is the mode
-- of η_G (overturning, side_slip, yawing). NULL maxima: the index is not defined for the vehicle.
CREATE TABLE results (
    job_id          INTEGER PRIMARY KEY REFERENCES jobs (id),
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
    reported_ms     INTEGER NOT NULL
);

-- V_c per (scenario, record), written as each ladder is decided (PHYSICS.md §7): the highest safe speed
-- below the first accident, 0 when the lowest speed already fails, the top speed with censored = 1 when
-- no speed fails.
CREATE TABLE critical_speeds (
    chain_id        INTEGER PRIMARY KEY REFERENCES chains (id),
    vc_m_s          REAL    NOT NULL,
    vc_kmh          REAL    NOT NULL,
    censored        INTEGER NOT NULL,
    first_accident_kmh REAL,
    decided_ms      INTEGER NOT NULL
);

-- Workers that registered (ids are never reused across restarts of the coordinator).
CREATE TABLE workers (
    id              INTEGER PRIMARY KEY,
    name            TEXT    NOT NULL,
    hostname        TEXT    NOT NULL,
    threads         INTEGER NOT NULL,
    cache_mb        INTEGER NOT NULL,
    solver_version  TEXT    NOT NULL,
    cpu_features    TEXT    NOT NULL,
    registered_ms   INTEGER NOT NULL,
    last_seen_ms    INTEGER NOT NULL,
    results         INTEGER NOT NULL DEFAULT 0
);

-- A convenience view: one row per job with its scenario, speed and result.
CREATE VIEW job_results AS
SELECT j.id AS job_id, s.id AS scenario_id, s.beta_deg, s.lane, s.u3s_m_s, s.vehicle, c.record,
       sp.value AS speed, sp.unit AS speed_unit, sp.kmh AS speed_kmh, j.state, j.attempts,
       r.eta_o, r.eta_s, r.eta_y, r.eta_g, r.governing, r.eta_g_t_s, r.eta_g_x_m, r.steps,
       r.wall_time_ms, r.worker_id, r.solver_version, c.wind_seed, c.road_seed
FROM jobs j
JOIN chains c ON c.id = j.chain_id
JOIN scenarios s ON s.id = c.scenario_id
JOIN speeds sp ON sp.id = j.speed_id
LEFT JOIN results r ON r.job_id = j.id;

-- Requests to a coordinator that may be running in another process (`wvbi retry --failed`): it picks
-- them up within a second, or at its next start.
CREATE TABLE requests (
    id          INTEGER PRIMARY KEY,
    kind        TEXT    NOT NULL CHECK (kind IN ('retry_failed')),
    created_ms  INTEGER NOT NULL,
    done_ms     INTEGER,
    outcome     TEXT
);
