//! The campaigns a seed runs, and what each job's result is.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use wvbi_coordinator::service;
use wvbi_coordinator::store::ResultRecord;
use wvbi_core::result_rules::ResultRules;
use wvbi_core::seeds::milli;
use wvbi_core::{Campaign, CampaignSources};
use wvbi_proto::v1 as pb;

/// η_G of a result sent by a worker that never ran the job: if one is ever stored, a check sees it.
pub const FORGED_ETA: f64 = 7.25;

/// How a seed's campaign is shaped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Shape {
    pub stop_at_first_accident: bool,
    pub max_attempts: u32,
    /// Two cases (lane 4 at 110°, lane 1 at 60°) instead of one.
    pub two_cases: bool,
    /// Four rungs (20–50 mph) instead of three (20–40 mph).
    pub four_rungs: bool,
    pub records: Records,
    /// The extension adds a gust (new scenarios) besides records and speeds.
    pub extension_adds_gust: bool,
}

/// `matrix.records` of a shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Records {
    Fixed(u64),
    /// Pilot 2, max 4 (6 after the extension), target Ŵ95 from [`TARGETS`].
    Adaptive(usize),
}

/// Target Ŵ95 of the adaptive shapes.
pub const TARGETS: [f64; 3] = [0.05, 0.3, 1.5];

impl Shape {
    /// A shape drawn from the seed.
    pub fn random(rng: &mut ChaCha8Rng) -> Shape {
        Shape {
            stop_at_first_accident: rng.random_bool(0.7),
            max_attempts: rng.random_range(1..=3),
            two_cases: rng.random_bool(0.4),
            four_rungs: rng.random_bool(0.5),
            records: if rng.random_bool(0.35) {
                Records::Adaptive(rng.random_range(0..TARGETS.len()))
            } else {
                Records::Fixed(rng.random_range(1..=3))
            },
            extension_adds_gust: rng.random_bool(0.3),
        }
    }

    /// The campaign file: the paper's inputs with this matrix and policy (leases of one second).
    pub fn text(&self, extended: bool) -> String {
        let paper = CampaignSources::embedded_paper().campaign_text;
        let head = paper.split("[matrix]").next().unwrap();
        let cases = if self.two_cases {
            "[{ lane = 4, beta_deg = [110] }, { lane = 1, beta_deg = [60] }]"
        } else {
            "[{ lane = 4, beta_deg = [110] }]"
        };
        let gusts = if extended && self.extension_adds_gust {
            "[28.16, 34.13]"
        } else {
            "[28.16]"
        };
        // The extension adds speeds below and above the ladder (and between, with four rungs).
        let (from, to, step) = match (self.four_rungs, extended) {
            (false, false) => (20, 40, 10),
            (false, true) => (10, 50, 10),
            (true, false) => (20, 50, 10),
            (true, true) => (15, 50, 5),
        };
        let records = match self.records {
            Records::Fixed(n) => format!("{}", if extended { n + 2 } else { n }),
            Records::Adaptive(t) => format!(
                "{{ pilot = 2, target_w95 = {}, max = {} }}",
                TARGETS[t],
                if extended { 6 } else { 4 }
            ),
        };
        format!(
            "{head}[matrix]\ncases = {cases}\ngusts_m_s = {gusts}\nvehicles = [\"vehicle1\"]\n\
             speeds = {{ from = {from}, to = {to}, step = {step}, unit = \"mph\" }}\n\
             records = {records}\n\n[policy]\nstop_at_first_accident = {}\nlease_s = 1\n\
             max_attempts = {}\n",
            self.stop_at_first_accident, self.max_attempts
        )
    }
}

/// A campaign as applied to the store.
pub struct Built {
    pub src: CampaignSources,
    pub campaign: Campaign,
    /// Its speed ladder in its unit (mph), ascending.
    pub ladder: Vec<f64>,
}

/// The paper's inputs with this campaign file, built.
pub fn build(text: String) -> Built {
    let mut src = CampaignSources::embedded_paper();
    src.campaign_text = text;
    let campaign = src.build().unwrap();
    let ladder = campaign.spec.matrix.as_ref().unwrap().speeds.values();
    Built {
        src,
        campaign,
        ladder,
    }
}

/// A shape's campaign and its extension, built once per shape.
pub struct Variant {
    pub base: Built,
    pub extended: Built,
}

/// The campaigns of a shape (built once per shape and process).
pub fn variant(shape: Shape) -> Arc<Variant> {
    static CACHE: OnceLock<Mutex<HashMap<Shape, Arc<Variant>>>> = OnceLock::new();
    let cache = CACHE.get_or_init(Default::default);
    if let Some(v) = cache.lock().unwrap().get(&shape) {
        return v.clone();
    }
    let v = Arc::new(Variant {
        base: build(shape.text(false)),
        extended: build(shape.text(true)),
    });
    cache.lock().unwrap().insert(shape, v.clone());
    v
}

/// The result rules (every shape has the same bridge, lanes and time step).
pub fn rules() -> &'static ResultRules {
    static RULES: OnceLock<ResultRules> = OnceLock::new();
    RULES.get_or_init(|| {
        let shape = Shape {
            stop_at_first_accident: true,
            max_attempts: 3,
            two_cases: true,
            four_rungs: true,
            records: Records::Fixed(1),
            extension_adds_gust: true,
        };
        service::result_rules(&build(shape.text(true)).campaign).unwrap()
    })
}

/// SplitMix64's finaliser.
pub fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A hash of the parts, in order.
pub fn hash(parts: &[u64]) -> u64 {
    parts.iter().fold(0x5EED, |h, p| mix(h ^ mix(*p)))
}

/// A hash as a number in [0, 1).
pub fn unit(h: u64) -> f64 {
    (h >> 11) as f64 / (1u64 << 53) as f64
}

/// η_G of a job (the assessed reading, over the deck), a function of the seed and the job's keys
/// only, like a real job's: each chain has a threshold speed above which it is mostly unsafe, about
/// one rung in ten breaks the pattern (ladders that are not monotone), and some are exactly 1 (an
/// accident: η_G ≥ 1).
pub fn true_eta(seed: u64, lane: u32, beta: f64, u3s: f64, record: u64, speed: f64) -> f64 {
    let chain = [
        seed,
        lane as u64,
        milli(beta) as u64,
        milli(u3s) as u64,
        record,
    ];
    let threshold = 5.0 + 55.0 * unit(hash(&chain));
    let h = hash(&[hash(&chain), milli(speed) as u64]);
    let (u, r) = (unit(h), h & 0xFF);
    let e = if speed >= threshold {
        1.0 + u
    } else {
        0.99 * u
    };
    if r < 24 {
        if e >= 1.0 {
            0.5 * u
        } else {
            1.0 + u
        }
    } else if r < 36 {
        1.0
    } else {
        e
    }
}

/// A result of `job` with deck η_G = `eta` that passes the result rules.
pub fn result_of(job: &pb::Job, eta: f64) -> pb::JobResult {
    let lane = job.scenario.as_ref().map_or(0, |s| s.lane);
    let deck = [eta, 0.5 * eta, 0.25 * eta];
    let crossing = deck.map(|x| x + 0.1);
    let r = rules().answer(lane, job.speed_m_s, crossing, deck).unwrap();
    wvbi_worker::client::result_message(job, &r, wvbi_core::SOLVER_VERSION.to_string())
}

/// The assessed η_G of a stored result (the campaigns assess the deck reading).
pub fn stored_eta(r: &ResultRecord) -> f64 {
    r.result.deck_eta[3].or(r.result.eta[3]).unwrap().value
}
