-- The accident ratios over the deck (docs/physics.md §7, `solver.assess`): every result also keeps its
-- maxima from the vehicle's front axle entering the deck to its rear axle leaving it. The columns of
-- 0001 (`eta_o` … `eta_g_x_m`, `governing`) keep their meaning: the maxima over the whole crossing,
-- approach and run-out included. The new columns are NULL where the index is not defined for the
-- vehicle, and in results stored before this migration. Which reading a campaign's V_c follows is its
-- `solver.assess` (default "deck"), in the campaign file of `campaign_specs`.
ALTER TABLE results ADD COLUMN deck_eta_o REAL;
ALTER TABLE results ADD COLUMN deck_eta_o_t_s REAL;
ALTER TABLE results ADD COLUMN deck_eta_o_x_m REAL;
ALTER TABLE results ADD COLUMN deck_eta_s REAL;
ALTER TABLE results ADD COLUMN deck_eta_s_t_s REAL;
ALTER TABLE results ADD COLUMN deck_eta_s_x_m REAL;
ALTER TABLE results ADD COLUMN deck_eta_y REAL;
ALTER TABLE results ADD COLUMN deck_eta_y_t_s REAL;
ALTER TABLE results ADD COLUMN deck_eta_y_x_m REAL;
ALTER TABLE results ADD COLUMN deck_eta_g REAL;
ALTER TABLE results ADD COLUMN deck_eta_g_t_s REAL;
ALTER TABLE results ADD COLUMN deck_eta_g_x_m REAL;
ALTER TABLE results ADD COLUMN deck_governing TEXT;

-- The convenience view gains the deck reading beside the whole crossing's (its old columns unchanged).
DROP VIEW job_results;
CREATE VIEW job_results AS
SELECT j.id AS job_id, s.id AS scenario_id, s.beta_deg, s.lane, s.u3s_m_s, s.vehicle, c.record,
       sp.value AS speed, sp.unit AS speed_unit, sp.kmh AS speed_kmh, j.state, j.attempts,
       r.eta_o, r.eta_s, r.eta_y, r.eta_g, r.governing, r.eta_g_t_s, r.eta_g_x_m, r.steps,
       r.wall_time_ms, r.worker_id, r.solver_version, c.wind_seed, c.road_seed,
       r.deck_eta_o, r.deck_eta_s, r.deck_eta_y, r.deck_eta_g, r.deck_governing, r.deck_eta_g_t_s,
       r.deck_eta_g_x_m
FROM jobs j
JOIN chains c ON c.id = j.chain_id
JOIN scenarios s ON s.id = c.scenario_id
JOIN speeds sp ON sp.id = j.speed_id
LEFT JOIN results r ON r.job_id = j.id;
