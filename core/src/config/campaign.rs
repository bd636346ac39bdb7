//! The campaign file (first part): name, seed, bridge file, and the site and input parameters of the
//! stochastic wind (paper §3.2, docs/physics.md §1) and pavement (paper §3.3, docs/physics.md §2). Every key has the
//! paper's value as its default; `examples/paper.toml` writes them all out.

use serde::{Deserialize, Serialize};

use super::matrix::Records;
use super::{check_range, parse_toml, Bridge, CampaignSources};
use crate::error::ConfigError;

/// The campaign file as written by the user.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CampaignSpec {
    pub name: String,
    /// Campaign seed: every stochastic record is a pure function of it and of the record's key values.
    pub seed: u64,
    /// Path of the bridge geometry file, relative to the campaign file.
    pub bridge: String,
    #[serde(default)]
    pub numerics: Numerics,
    #[serde(default)]
    pub wind: WindSettings,
    #[serde(default)]
    pub road: RoadSettings,
    #[serde(default)]
    pub solver: super::solver::SolverSection,
    #[serde(default)]
    pub vehicles: Vec<super::solver::VehicleEntry>,
    /// The campaign matrix (the farm runs it; single-case commands do not need it).
    #[serde(default)]
    pub matrix: Option<super::matrix::MatrixSpec>,
    #[serde(default)]
    pub policy: super::matrix::PolicySpec,
}

/// Settings that affect how numbers are computed, not what is computed.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields)]
pub struct Numerics {
    #[serde(default)]
    pub kernels: Kernels,
}

/// Which FFT kernels to use. wvbi's own kernels never use fused multiply–add or run-time CPU dispatch and
/// use a pure-Rust `libm`, so they give the same bits on every x86-64 or AArch64 CPU. RustFFT picks AVX,
/// SSE or NEON code at run time (`native`), which agrees with the scalar code only to rounding: a cluster
/// whose workers have different CPU features and must agree bit for bit sets `portable` (scalar FFT,
/// about 2–3× slower FFTs).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum Kernels {
    #[default]
    Native,
    Portable,
}

/// How the discrete spectrum's variance relates to the target σ (docs/physics.md §1).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum Variance {
    /// Amplitudes √(2 G(f_k) Δf) as they are: the record's variance is the discrete sum over
    /// Δf ≤ f_k ≤ f_max, a little below σ² (the part below Δf and above f_max is missing).
    #[default]
    Discrete,
    /// Each point's spectrum is scaled so that the discrete sum equals the nominal σ².
    Nominal,
}

/// Turbulent wind parameters (paper §3.2; docs/physics.md §1). Component order is (u, v, w): along-flow,
/// across-flow, vertical.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct WindSettings {
    /// Terrain roughness length z0 of the log profile U_j = k_r ln(z_j/z0) U_10, m.
    pub roughness_length_m: f64,
    /// Terrain factor k_r of the log profile.
    pub terrain_factor: f64,
    /// U_10 / U_b, U_b the mean speed at the lowest deck point (paper: 0.82).
    pub u10_over_ub: f64,
    /// I_i / I_u with I_u = 1/ln(z/z0) (paper: 1, 0.75, 0.5).
    pub intensity_ratios: [f64; 3],
    /// Integral length scales L_u, L_v, L_w, m.
    pub length_scales_m: [f64; 3],
    /// Kaimal A of Eq. 6 per component.
    pub kaimal_a: [f64; 3],
    /// The ratio B/A in Eq. 6's denominator (1 + B f̃)^(5/3); 1.5 makes the spectrum integrate to σ².
    pub kaimal_b_over_a: f64,
    /// Davenport coherence decay across the flow (x̂) per component.
    pub coherence_cx: [f64; 3],
    /// Davenport coherence decay in the vertical (ẑ) per component.
    pub coherence_cz: [f64; 3],
    /// Time step of the records, s.
    pub dt_s: f64,
    /// Frequency step Δf, Hz; the record is periodic with period 1/Δf.
    pub df_hz: f64,
    /// Band limit: harmonics above f_max are not synthesised **(choice; see docs/inputs.md)**.
    pub f_max_hz: f64,
    /// Nominal 3-s gust factor G = U_3s/U_b used to turn a gust level into U_b **(choice: 1.25)**.
    pub gust_factor: f64,
    /// Averaging time of the gust, s.
    pub gust_averaging_s: f64,
    /// The gust is measured over t ∈ [0, gust_window_s) of the record **(choice)**.
    pub gust_window_s: f64,
    pub variance: Variance,
    /// Log-spaced anchor frequencies per decade at which the coherence Cholesky factors are computed and
    /// between which they are interpolated **(choice; see docs/inputs.md)**.
    pub anchors_per_decade: u32,
    /// Paper §3.5: β and 180° − β share wind records; the one below 90° uses the x-mirrored record of
    /// the one above **(choice: on)**. Off: every β has records generated for its own geometry.
    pub symmetric_records: bool,
}

impl Default for WindSettings {
    fn default() -> Self {
        WindSettings {
            roughness_length_m: 0.05,
            terrain_factor: 0.19,
            u10_over_ub: 0.82,
            intensity_ratios: [1.0, 0.75, 0.5],
            length_scales_m: [139.0, 34.75, 13.9],
            kaimal_a: [6.8, 9.4, 9.4],
            kaimal_b_over_a: 1.5,
            coherence_cx: [10.0, 6.5, 6.5],
            coherence_cz: [10.0, 6.5, 3.0],
            dt_s: 0.01,
            df_hz: 0.001,
            f_max_hz: 5.0,
            gust_factor: 1.25,
            gust_averaging_s: 3.0,
            gust_window_s: 600.0,
            variance: Variance::Discrete,
            anchors_per_decade: 24,
            symmetric_records: true,
        }
    }
}

/// ISO 8608 road class, by its geometric-mean G_d(n0).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
pub enum RoadClass {
    A,
    B,
    C,
    D,
    E,
    F,
    G,
    H,
}

impl RoadClass {
    /// Geometric mean of G_d(n0) for the class, m³ (n0 = 0.1 cycles/m): 16e-6 for A, ×4 per class.
    pub fn gd_n0(self) -> f64 {
        16e-6 * 4f64.powi(self as i32)
    }

    pub fn name(self) -> &'static str {
        ["A", "B", "C", "D", "E", "F", "G", "H"][self as usize]
    }
}

/// Two-track coherence model (docs/physics.md §2).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum RoadCoherenceModel {
    /// Isotropic surface with waviness 2: γ(n, d) = z K₁(z), z = 2π n d **(choice, default)**.
    #[default]
    Isotropic,
    /// Independent tracks, γ = 0.
    None,
    /// Identical tracks, γ = 1.
    Full,
    /// γ(n) from a CSV (columns n [cycles/m], γ), linear interpolation, held constant beyond its ends;
    /// the same for every track separation.
    Table,
}

/// Pavement parameters (paper §3.3; docs/physics.md §2).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct RoadSettings {
    pub class: RoadClass,
    /// Overrides the class's G_d(n0), m³.
    pub gd_n0: Option<f64>,
    /// Reference spatial frequency n0, cycles/m.
    pub n0: f64,
    /// Exponent w of G_d(n) = G_d(n0) (n/n0)^−w.
    pub waviness: f64,
    pub n_min: f64,
    pub n_max: f64,
    /// Spatial frequency step; the synthesised profile is periodic with period 1/Δn.
    pub dn: f64,
    /// Grid spacing of the FFT synthesis; values between grid points are interpolated linearly.
    pub dx_m: f64,
    /// Approach before the deck in the direction of travel, m.
    pub approach_m: f64,
    /// Run-out after the deck, m.
    pub runout_m: f64,
    pub coherence: RoadCoherenceModel,
    /// CSV file for `coherence = "table"`, relative to the campaign file.
    pub coherence_table: Option<String>,
    /// Track separation used by `wvbi inputs road` when none is given, m (vehicle 1's 2b).
    pub default_track_distance_m: f64,
}

impl Default for RoadSettings {
    fn default() -> Self {
        RoadSettings {
            class: RoadClass::A,
            gd_n0: None,
            n0: 0.1,
            waviness: 2.0,
            n_min: 6.3e-4,
            n_max: 20.0,
            dn: 1e-4,
            dx_m: 0.02,
            approach_m: 250.0,
            runout_m: 50.0,
            coherence: RoadCoherenceModel::Isotropic,
            coherence_table: None,
            default_track_distance_m: 2.2,
        }
    }
}

impl RoadSettings {
    /// The road quality parameter G_d(n0) in use, m³.
    pub fn gd_n0_value(&self) -> f64 {
        self.gd_n0.unwrap_or_else(|| self.class.gd_n0())
    }
}

impl CampaignSpec {
    /// Parses a campaign file's text.
    pub fn parse(file: &str, text: &str) -> Result<Self, ConfigError> {
        parse_toml(file, text)
    }
}

/// A vehicle of the campaign, parsed, with its coefficient tables.
#[derive(Debug, Clone)]
pub struct CampaignVehicle {
    pub name: String,
    pub file: crate::vehicle::VehicleFile,
    pub model: crate::vehicle::VehicleModel,
    pub aero: crate::loads::VehicleCoefficients,
    pub lane_aero: Vec<(u32, crate::loads::VehicleCoefficients)>,
}

impl CampaignVehicle {
    /// The coefficient table for a lane.
    pub fn aero_for(&self, lane: u32) -> &crate::loads::VehicleCoefficients {
        self.lane_aero
            .iter()
            .find(|(l, _)| *l == lane)
            .map_or(&self.aero, |(_, t)| t)
    }
}

/// A validated campaign with its bridge and tables.
#[derive(Debug, Clone)]
pub struct Campaign {
    pub spec: CampaignSpec,
    pub bridge: Bridge,
    /// (n, γ) points of a user coherence table, when `road.coherence = "table"`.
    pub road_coherence_table: Vec<(f64, f64)>,
    pub vehicles: Vec<CampaignVehicle>,
    pub deck_coefficients: crate::loads::DeckCoefficients,
    /// The text of `solver.modal_model`, when it names a native JSON file.
    pub modal_model_text: Option<(String, String)>,
    /// The five files of `solver.modal_model`, when it names an MDyn/ABAQUS modal folder: the folder
    /// as written in the campaign file and the texts in the order of [`crate::modal::mdyn::FILES`].
    pub modal_folder: Option<(String, Vec<String>)>,
    /// The bridge file's name as the campaign sources give it (for messages).
    pub bridge_file: String,
}

impl Campaign {
    pub(crate) fn from_sources(src: &CampaignSources) -> Result<Self, ConfigError> {
        let file = src.campaign_name.as_str();
        let spec = CampaignSpec::parse(file, &src.campaign_text)?;
        validate_wind(file, &spec.wind)?;
        validate_road(file, &spec.road)?;
        if spec.name.trim().is_empty() {
            return Err(ConfigError::invalid(file, "name", "must not be empty"));
        }
        check_path_keys(file, &spec)?;
        let bridge = Bridge::parse(&src.bridge_name, &src.bridge_text)?;
        let road_coherence_table = match (spec.road.coherence, &spec.road.coherence_table) {
            (RoadCoherenceModel::Table, Some(t)) => {
                let text = src
                    .tables
                    .iter()
                    .find(|(n, _)| n == t)
                    .map(|(_, s)| s.as_str())
                    .ok_or_else(|| ConfigError::Io {
                        file: t.clone(),
                        message: "table not provided".into(),
                    })?;
                parse_coherence_table(t, text)?
            }
            (RoadCoherenceModel::Table, None) => {
                return Err(ConfigError::invalid(
                    file,
                    "road.coherence_table",
                    "is required when road.coherence = \"table\"",
                ))
            }
            (_, Some(_)) => {
                return Err(ConfigError::invalid(
                    file,
                    "road.coherence_table",
                    "is only allowed with road.coherence = \"table\"",
                ))
            }
            _ => Vec::new(),
        };
        let table = |name: &str| -> Result<&str, ConfigError> {
            src.tables
                .iter()
                .find(|(n, _)| n == name)
                .map(|(_, s)| s.as_str())
                .ok_or_else(|| ConfigError::Io {
                    file: name.to_string(),
                    message: "file not provided".into(),
                })
        };
        let sv = &spec.solver;
        check_range(file, "solver.dt_s", sv.dt_s, 1e-5, 0.1)?;
        check_range(file, "solver.newmark_beta", sv.newmark_beta, 0.0, 0.5)?;
        check_range(file, "solver.newmark_gamma", sv.newmark_gamma, 0.5, 1.0)?;
        check_range(file, "solver.friction", sv.friction, 1e-3, 2.0)?;
        check_range(
            file,
            "solver.air_density_kg_m3",
            sv.air_density_kg_m3,
            0.5,
            2.0,
        )?;
        check_range(file, "solver.m1", sv.m1, -2.0, 2.0)?;
        check_range(file, "solver.mode_cap_hz", sv.mode_cap_hz, 0.01, 100.0)?;
        if sv.max_modes == 0 {
            return Err(ConfigError::invalid(
                file,
                "solver.max_modes",
                "0 keeps no mode (the bridge would not move); allowed: 1 or more (default 400)",
            ));
        }
        check_range(file, "solver.tyre_patch_m", sv.tyre_patch_m, 0.0, 2.0)?;
        check_range(
            file,
            "solver.aeroelastic_coupling_threshold",
            sv.aeroelastic_coupling_threshold,
            0.0,
            1e6,
        )?;
        let deck_coefficients = match &sv.deck_coefficients {
            Some(t) => crate::loads::DeckCoefficients::parse(t, table(t)?)?,
            None => crate::loads::DeckCoefficients::generic(),
        };
        let folder_file = |t: &str, f: &str| format!("{}/{f}", t.trim_end_matches('/'));
        // `check_path_keys` refused an empty `solver.modal_model`.
        let (modal_model_text, modal_folder) = match &sv.modal_model {
            Some(t)
                if src.tables.iter().all(|(n, _)| n != t) && {
                    let first = folder_file(t, crate::modal::mdyn::FILES[0]);
                    src.tables.iter().any(|(n, _)| *n == first)
                } =>
            {
                let texts = crate::modal::mdyn::FILES
                    .iter()
                    .map(|f| table(&folder_file(t, f)).map(str::to_string))
                    .collect::<Result<Vec<_>, _>>()?;
                (None, Some((t.clone(), texts)))
            }
            Some(t) => (Some((t.clone(), table(t)?.to_string())), None),
            None => (None, None),
        };
        check_modal_girder(file, &src.bridge_name, sv, &bridge, modal_folder.is_some())?;
        let mut vehicles = Vec::new();
        for (i, v) in spec.vehicles.iter().enumerate() {
            if vehicles.iter().any(|x: &CampaignVehicle| x.name == v.name) {
                return Err(ConfigError::invalid(
                    file,
                    format!("vehicles[{i}].name"),
                    format!("`{}` is defined twice", v.name),
                ));
            }
            let vf = crate::vehicle::VehicleFile::parse(&v.file, table(&v.file)?)?;
            let coeffs = |t: &str| crate::loads::VehicleCoefficients::parse(t, table(t)?);
            let aero = match &v.aero_table {
                Some(t) => coeffs(t)?,
                None => crate::loads::VehicleCoefficients::generic(),
            };
            let mut lane_aero = Vec::new();
            for (k, lt) in v.lane_aero_tables.iter().enumerate() {
                if bridge.lane(lt.lane).is_err() {
                    return Err(ConfigError::invalid(
                        file,
                        format!("vehicles[{i}].lane_aero_tables[{k}].lane"),
                        format!("lane {} is not a lane of the bridge", lt.lane),
                    ));
                }
                let key = format!("vehicles[{i}].lane_aero_tables[{k}]");
                let t = match (&lt.file, &lt.derive) {
                    (Some(f), None) => coeffs(f)?,
                    (None, Some(d)) => crate::loads::LaneDerivation::parse(d, table(d)?)?
                        .derive(d, &aero, lt.lane)?,
                    _ => return Err(ConfigError::invalid(
                        file,
                        key,
                        "give either `file` (a lane CSV) or `derive` (a lane derivation TOML), \
                             one of them",
                    )),
                };
                lane_aero.push((lt.lane, t));
            }
            let model = vf.model();
            vehicles.push(CampaignVehicle {
                name: v.name.clone(),
                file: vf,
                model,
                aero,
                lane_aero,
            });
        }
        if let Some(m) = &spec.matrix {
            validate_matrix(file, m, &bridge, &vehicles)?;
        }
        let p = &spec.policy;
        check_range(file, "policy.lease_s", p.lease_s, 1.0, 86_400.0)?;
        if !(1..=100).contains(&p.max_attempts) {
            return Err(ConfigError::invalid(
                file,
                "policy.max_attempts",
                format!("{} is out of range; allowed: 1 to 100", p.max_attempts),
            ));
        }
        Ok(Campaign {
            spec,
            bridge,
            road_coherence_table,
            vehicles,
            deck_coefficients,
            modal_model_text,
            modal_folder,
            bridge_file: src.bridge_name.clone(),
        })
    }

    /// The vehicle with this name, or an error listing the campaign's vehicles.
    pub fn vehicle(&self, name: &str) -> Result<&CampaignVehicle, crate::error::InputError> {
        self.vehicles
            .iter()
            .find(|v| v.name == name)
            .ok_or_else(|| crate::error::InputError::OutOfRange {
                what: "vehicle",
                value: name.to_string(),
                allowed: self
                    .vehicles
                    .iter()
                    .map(|v| v.name.clone())
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }

    /// Parses a campaign whose texts are given directly (tests and embedded examples).
    pub fn from_texts(
        campaign_name: &str,
        campaign: &str,
        bridge_name: &str,
        bridge: &str,
    ) -> Result<Self, ConfigError> {
        CampaignSources {
            campaign_name: campaign_name.into(),
            campaign_text: campaign.into(),
            bridge_name: bridge_name.into(),
            bridge_text: bridge.into(),
            tables: Vec::new(),
        }
        .build()
    }
}

impl Campaign {
    /// The name of the one girder of an MDyn/ABAQUS modal folder: `solver.modal_girder`, else the bridge
    /// file's only girder (the campaign checks that one of them is given when the folder is used).
    pub fn modal_folder_girder(&self) -> &str {
        self.spec
            .solver
            .modal_girder
            .as_deref()
            .unwrap_or(&self.bridge.spec.girders[0].name)
    }
}

/// `solver.modal_girder`: the bridge girder an MDyn/ABAQUS folder's one girder models. Only with a
/// folder; required when the bridge file has several girders; one of the bridge file's girders.
fn check_modal_girder(
    file: &str,
    bridge_file: &str,
    sv: &super::solver::SolverSection,
    bridge: &Bridge,
    folder: bool,
) -> Result<(), ConfigError> {
    let names: Vec<String> = bridge
        .spec
        .girders
        .iter()
        .map(|g| format!("`{}`", g.name))
        .collect();
    let key = "solver.modal_girder";
    match (&sv.modal_girder, folder) {
        (Some(_), false) => Err(ConfigError::invalid(
            file,
            key,
            "is only for an MDyn/ABAQUS modal folder as solver.modal_model; a native modal file \
             and the bridge file's FE model name their girders themselves (leave the key out)",
        )),
        (Some(g), true) if !bridge.spec.girders.iter().any(|b| b.name == *g) => {
            Err(ConfigError::invalid(
                file,
                key,
                format!(
                    "`{g}` is not a girder of the bridge file {bridge_file}; allowed: {}",
                    names.join(", ")
                ),
            ))
        }
        (None, true) if bridge.spec.girders.len() > 1 => Err(ConfigError::invalid(
            file,
            key,
            format!(
                "is needed: the MDyn/ABAQUS modal folder {} models one girder (its vehicle path) \
                 and the bridge file {bridge_file} has {} girders; name the one it models \
                 (allowed: {})",
                sv.modal_model.as_deref().unwrap_or_default(),
                names.len(),
                names.join(", ")
            ),
        )),
        _ => Ok(()),
    }
}

/// Every key that names a file must name one: an empty value would otherwise be read as the campaign's
/// folder (`cannot read: Is a directory`, or a modal folder's files looked up at the file system's
/// root), an error that names no key.
pub(crate) fn check_path_keys(file: &str, spec: &CampaignSpec) -> Result<(), ConfigError> {
    let empty = |v: &Option<String>| v.as_deref().is_some_and(|s| s.trim().is_empty());
    let refuse = |key: String, what: &str| Err(ConfigError::invalid(file, key, what));
    if spec.bridge.trim().is_empty() {
        return refuse(
            "bridge".into(),
            "is empty; give the bridge geometry file, a path relative to the campaign file \
             (e.g. bridge = \"orwell.toml\")",
        );
    }
    if empty(&spec.solver.modal_model) {
        return refuse(
            "solver.modal_model".into(),
            "is empty; give a native .json modal file or an MDyn/ABAQUS modal folder \
             (a path relative to the campaign file), or leave the key out",
        );
    }
    let table =
        "is empty; give a CSV file, a path relative to the campaign file, or leave the key out";
    if empty(&spec.road.coherence_table) {
        return refuse("road.coherence_table".into(), table);
    }
    if empty(&spec.solver.deck_coefficients) {
        return refuse("solver.deck_coefficients".into(), table);
    }
    for (i, v) in spec.vehicles.iter().enumerate() {
        if v.file.trim().is_empty() {
            return refuse(
                format!("vehicles[{i}].file"),
                "is empty; give the vehicle file, a path relative to the campaign file",
            );
        }
        if empty(&v.aero_table) {
            return refuse(format!("vehicles[{i}].aero_table"), table);
        }
        for (k, t) in v.lane_aero_tables.iter().enumerate() {
            let key = format!("vehicles[{i}].lane_aero_tables[{k}]");
            if empty(&t.file) {
                return refuse(
                    format!("{key}.file"),
                    "is empty; give the lane's CSV file, a path relative to the campaign file",
                );
            }
            if empty(&t.derive) {
                return refuse(
                    format!("{key}.derive"),
                    "is empty; give the lane derivation TOML file, a path relative to the campaign \
                     file",
                );
            }
        }
    }
    Ok(())
}

fn validate_wind(file: &str, w: &WindSettings) -> Result<(), ConfigError> {
    check_range(
        file,
        "wind.roughness_length_m",
        w.roughness_length_m,
        1e-5,
        5.0,
    )?;
    check_range(file, "wind.terrain_factor", w.terrain_factor, 0.01, 1.0)?;
    check_range(file, "wind.u10_over_ub", w.u10_over_ub, 0.1, 2.0)?;
    for c in 0..3 {
        let comp = ["u", "v", "w"][c];
        check_range(
            file,
            &format!("wind.intensity_ratios[{c}] ({comp})"),
            w.intensity_ratios[c],
            0.0,
            5.0,
        )?;
        check_range(
            file,
            &format!("wind.length_scales_m[{c}] ({comp})"),
            w.length_scales_m[c],
            0.1,
            1e4,
        )?;
        check_range(
            file,
            &format!("wind.kaimal_a[{c}] ({comp})"),
            w.kaimal_a[c],
            1e-3,
            1e3,
        )?;
        check_range(
            file,
            &format!("wind.coherence_cx[{c}] ({comp})"),
            w.coherence_cx[c],
            0.0,
            1e3,
        )?;
        check_range(
            file,
            &format!("wind.coherence_cz[{c}] ({comp})"),
            w.coherence_cz[c],
            0.0,
            1e3,
        )?;
    }
    check_range(file, "wind.kaimal_b_over_a", w.kaimal_b_over_a, 1e-3, 1e3)?;
    check_range(file, "wind.dt_s", w.dt_s, 1e-4, 1.0)?;
    check_range(file, "wind.df_hz", w.df_hz, 1e-5, 1.0)?;
    let nyquist = 0.5 / w.dt_s;
    check_range(
        file,
        "wind.f_max_hz",
        w.f_max_hz,
        10.0 * w.df_hz,
        nyquist * 0.999,
    )?;
    let n = 1.0 / (w.df_hz * w.dt_s);
    if (n - n.round()).abs() > 1e-6 {
        return Err(ConfigError::invalid(
            file,
            "wind.df_hz",
            format!("1/(df·dt) = {n} must be a whole number of samples per period"),
        ));
    }
    check_range(file, "wind.gust_factor", w.gust_factor, 1.0, 3.0)?;
    let period = 1.0 / w.df_hz;
    check_range(
        file,
        "wind.gust_averaging_s",
        w.gust_averaging_s,
        w.dt_s,
        period,
    )?;
    check_range(
        file,
        "wind.gust_window_s",
        w.gust_window_s,
        w.gust_averaging_s,
        period,
    )?;
    if !(2..=200).contains(&w.anchors_per_decade) {
        return Err(ConfigError::invalid(
            file,
            "wind.anchors_per_decade",
            format!(
                "{} is out of range; allowed: 2 to 200",
                w.anchors_per_decade
            ),
        ));
    }
    Ok(())
}

fn validate_road(file: &str, r: &RoadSettings) -> Result<(), ConfigError> {
    if let Some(g) = r.gd_n0 {
        check_range(file, "road.gd_n0", g, 0.0, 1.0)?;
    }
    check_range(file, "road.n0", r.n0, 1e-4, 10.0)?;
    check_range(file, "road.waviness", r.waviness, 0.5, 5.0)?;
    check_range(file, "road.dn", r.dn, 1e-6, 1.0)?;
    check_range(file, "road.n_min", r.n_min, 0.0, 100.0)?;
    check_range(file, "road.n_max", r.n_max, r.n_min + r.dn, 100.0)?;
    check_range(file, "road.dx_m", r.dx_m, 1e-4, 0.5 / r.n_max * 0.999_999)?;
    let n = 1.0 / (r.dn * r.dx_m);
    if (n - n.round()).abs() > 1e-6 {
        return Err(ConfigError::invalid(
            file,
            "road.dx_m",
            format!("1/(dn·dx) = {n} must be a whole number of grid points per period"),
        ));
    }
    check_range(file, "road.approach_m", r.approach_m, 0.0, 1e4)?;
    check_range(file, "road.runout_m", r.runout_m, 0.0, 1e4)?;
    check_range(
        file,
        "road.default_track_distance_m",
        r.default_track_distance_m,
        0.0,
        10.0,
    )?;
    Ok(())
}

/// Parses a two-column CSV (n [cycles/m], γ ∈ [0, 1]) with an optional header line.
fn parse_coherence_table(file: &str, text: &str) -> Result<Vec<(f64, f64)>, ConfigError> {
    let mut pts: Vec<(f64, f64)> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let cols: Vec<&str> = line.split(',').map(str::trim).collect();
        let parsed = (cols.len() == 2).then(|| (cols[0].parse::<f64>(), cols[1].parse::<f64>()));
        match parsed {
            Some((Ok(n), Ok(g))) => {
                if !(0.0..=1.0).contains(&g) || !n.is_finite() || n < 0.0 {
                    return Err(ConfigError::line(
                        file,
                        i + 1,
                        format!("n = {n}, γ = {g}: need n ≥ 0 and 0 ≤ γ ≤ 1"),
                    ));
                }
                if pts.last().is_some_and(|p| p.0 >= n) {
                    return Err(ConfigError::line(file, i + 1, "n must increase"));
                }
                pts.push((n, g));
            }
            _ if pts.is_empty() && i == 0 => {} // header
            _ => {
                return Err(ConfigError::line(
                    file,
                    i + 1,
                    format!("`{line}`: expected two numbers `n, gamma`"),
                ))
            }
        }
    }
    if pts.is_empty() {
        return Err(ConfigError::Parse {
            file: file.into(),
            message: "has no rows".into(),
        });
    }
    Ok(pts)
}

fn validate_matrix(
    file: &str,
    m: &super::matrix::MatrixSpec,
    bridge: &Bridge,
    vehicles: &[CampaignVehicle],
) -> Result<(), ConfigError> {
    if m.cases.is_empty() {
        return Err(ConfigError::invalid(
            file,
            "matrix.cases",
            "needs at least one { lane, beta_deg } case",
        ));
    }
    let lanes: Vec<String> = bridge.lanes.iter().map(|l| l.id.to_string()).collect();
    let mut seen = Vec::new();
    for (i, c) in m.cases.iter().enumerate() {
        if bridge.lane(c.lane).is_err() {
            return Err(ConfigError::invalid(
                file,
                format!("matrix.cases[{i}].lane"),
                format!(
                    "lane {} is not a lane of the bridge; allowed: {}",
                    c.lane,
                    lanes.join(", ")
                ),
            ));
        }
        if c.beta_deg.is_empty() {
            return Err(ConfigError::invalid(
                file,
                format!("matrix.cases[{i}].beta_deg"),
                "needs at least one angle",
            ));
        }
        for (k, &b) in c.beta_deg.iter().enumerate() {
            check_range(
                file,
                &format!("matrix.cases[{i}].beta_deg[{k}]"),
                b,
                10.0,
                170.0,
            )?;
            let key = (c.lane, crate::seeds::milli(b));
            if seen.contains(&key) {
                return Err(ConfigError::invalid(
                    file,
                    format!("matrix.cases[{i}].beta_deg[{k}]"),
                    format!("lane {} at {b}° is listed twice", c.lane),
                ));
            }
            seen.push(key);
        }
    }
    if m.gusts_m_s.is_empty() {
        return Err(ConfigError::invalid(
            file,
            "matrix.gusts_m_s",
            "needs at least one gust level",
        ));
    }
    for (k, &g) in m.gusts_m_s.iter().enumerate() {
        check_range(file, &format!("matrix.gusts_m_s[{k}]"), g, 0.1, 250.0)?;
        if m.gusts_m_s[..k]
            .iter()
            .any(|&x| crate::seeds::milli(x) == crate::seeds::milli(g))
        {
            return Err(ConfigError::invalid(
                file,
                format!("matrix.gusts_m_s[{k}]"),
                format!("{g} is listed twice"),
            ));
        }
    }
    if m.vehicles.is_empty() {
        return Err(ConfigError::invalid(
            file,
            "matrix.vehicles",
            "needs at least one vehicle",
        ));
    }
    let names: Vec<&str> = vehicles.iter().map(|v| v.name.as_str()).collect();
    for (k, v) in m.vehicles.iter().enumerate() {
        if let Some(first) = m.vehicles[..k].iter().position(|x| x == v) {
            return Err(ConfigError::invalid(
                file,
                format!("matrix.vehicles[{k}]"),
                format!(
                    "`{v}` is listed twice (also matrix.vehicles[{first}]); list each vehicle once \
                     (allowed: {})",
                    names.join(", ")
                ),
            ));
        }
        if !names.contains(&v.as_str()) {
            return Err(ConfigError::invalid(
                file,
                format!("matrix.vehicles[{k}]"),
                format!(
                    "`{v}` is not a [[vehicles]] entry; allowed: {}",
                    names.join(", ")
                ),
            ));
        }
    }
    let s = &m.speeds;
    check_range(file, "matrix.speeds.from", s.from, 1e-3, 500.0)?;
    check_range(file, "matrix.speeds.to", s.to, s.from, 500.0)?;
    check_range(file, "matrix.speeds.step", s.step, 1e-3, 500.0)?;
    let top = s.values().last().copied().unwrap_or(s.from) * s.unit.to_m_s();
    if top > 150.0 {
        return Err(ConfigError::invalid(
            file,
            "matrix.speeds.to",
            "speeds above 150 m/s are not allowed",
        ));
    }
    match m.records {
        Records::Fixed(n) => check_count(file, "matrix.records", n, 1, 1_000_000)?,
        Records::Adaptive(a) => {
            // The estimate after every record costs B k draws: B N² / 2 per scenario over a campaign
            // and again when a coordinator restarts (docs/physics.md §8.5).
            check_count(file, "matrix.records.max", a.max, 2, 1000)?;
            if a.pilot < 2 || a.pilot > a.max {
                return Err(ConfigError::invalid(
                    file,
                    "matrix.records.pilot",
                    format!(
                        "{} is out of range; allowed: 2 (one record has no spread) to max = {}",
                        a.pilot, a.max
                    ),
                ));
            }
            if !(a.target_w95.is_finite() && a.target_w95 > 0.0 && a.target_w95 <= 2.0) {
                return Err(ConfigError::invalid(
                    file,
                    "matrix.records.target_w95",
                    format!(
                        "{} is out of range; allowed: a width above 0 and at most 2 (the paper's is 0.15)",
                        a.target_w95
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// A count of records within `min..=max`.
fn check_count(file: &str, field: &str, n: u64, min: u64, max: u64) -> Result<(), ConfigError> {
    if n < min || n > max {
        return Err(ConfigError::invalid(
            file,
            field,
            format!("{n} is out of range; allowed: {min} to {max}"),
        ));
    }
    Ok(())
}
