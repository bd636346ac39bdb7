-- The bootstrap of each scenario's V_c sample (paper §4.1, Eq. 7; docs/physics.md §8), kept current by
-- the coordinator while it runs and once more when it stops, so that `wvbi results --stats` reads it
-- instead of resampling. One row per scenario with at least one decided V_c: the default bootstrap
-- (B = `replicates` resamples per N_r, N_r = 1 … N) of its decided V_c in km/h, in record order.
--
-- A row is valid for a sample only if its fingerprint matches: `records` (N), `sample_sha256` (SHA-256,
-- hex, of the N km/h values as 8-byte little-endian IEEE 754 binary64, in record order), `replicates`,
-- `seed` (the scenario's bootstrap seed, unsigned 64-bit stored as its two's-complement bits),
-- `method_version` (the version of the resampling and percentile method) and `format_version` (the
-- layout of `curve`). Anything else is recomputed.
--
-- `curve` (format 1): for N_r = 1, 2, …, N in order, five 8-byte little-endian binary64 values:
-- mean of the replicate means, P2.5, P97.5, W95 = P97.5 − P2.5 and Ŵ95 = W95 / mean (NaN when the mean
-- is 0: unsafe at every speed); N × 40 bytes. No replicate means are kept. `computed_ms`: when it was
-- computed (ms since the Unix epoch).
CREATE TABLE scenario_statistics (
    scenario_id     INTEGER PRIMARY KEY REFERENCES scenarios (id),
    records         INTEGER NOT NULL,
    sample_sha256   TEXT    NOT NULL,
    replicates      INTEGER NOT NULL,
    seed            INTEGER NOT NULL,
    method_version  INTEGER NOT NULL,
    format_version  INTEGER NOT NULL,
    curve           BLOB    NOT NULL,
    computed_ms     INTEGER NOT NULL
);
