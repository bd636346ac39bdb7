-- V_c sets with their governing mode, and the adaptive records design's state per scenario
-- (docs/store.md, docs/physics.md §8).

-- V_c in the ladder's own unit (mph for the paper's ladder), beside m/s and km/h, and the mode of the
-- first accident's η_G in the campaign's assessed reading (NULL for a censored V_c). Rows decided
-- before this migration get their speed here; a coordinator that resumes the campaign fills in
-- their mode.
ALTER TABLE critical_speeds ADD COLUMN vc_speed REAL;
ALTER TABLE critical_speeds ADD COLUMN governing TEXT;
UPDATE critical_speeds SET vc_speed = CASE
    WHEN vc_kmh = 0 THEN 0
    ELSE (SELECT sp.value FROM speeds sp WHERE abs(sp.kmh - critical_speeds.vc_kmh) < 1e-9 LIMIT 1)
END;

-- One row per scenario of a campaign with `matrix.records = { pilot, target_w95, max }`, kept current
-- by the coordinator: records released (0..released run, the rest are held), the prefix of decided
-- records the last estimate used, that estimate (mean V_c km/h and Ŵ95 at N_r = evaluated), the
-- records it asks for, and the stage (pilot, growing, unsafe_at_every_speed, under_target,
-- reached_need, capped_at_max).
CREATE TABLE adaptive_scenarios (
    scenario_id     INTEGER PRIMARY KEY REFERENCES scenarios (id),
    released        INTEGER NOT NULL,
    evaluated       INTEGER NOT NULL,
    mean_vc_kmh     REAL,
    w95_normalised  REAL,
    need            INTEGER,
    target_w95      REAL    NOT NULL,
    max_records     INTEGER NOT NULL,
    stage           TEXT    NOT NULL,
    updated_ms      INTEGER NOT NULL
);
