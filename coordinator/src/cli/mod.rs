//! The `wvbi` command line: one module per command (or group of commands). Each parses its arguments
//! (a clap `Args` struct), calls the library (`wvbi_core`, `wvbi_coordinator`, `wvbi_worker`) and prints
//! through [`output`]. No SQL, physics or file-format parsing lives here.

#[macro_use]
pub mod output;
mod bench;
mod bench_farm;
mod bench_report;
mod bench_stats;
mod bridge;
mod campaign_bench;
mod check;
mod db;
mod inputs;
mod npy;
mod plan;
mod probabilities;
mod progress;
mod protocol;
mod report;
mod results;
mod retry;
mod run;
mod schema;
mod serve;
mod simulate;
mod simulate_plot;
mod stats;
mod status;
mod verify;

use std::path::PathBuf;

use anyhow::Result;
use clap::{CommandFactory, Parser, Subcommand, ValueEnum};
use wvbi_core::wind::Frame;

#[derive(Parser)]
#[command(
    name = "wvbi",
    version,
    about = "Wind–vehicle–bridge interaction driving-safety campaigns"
)]
struct Cli {
    /// Worker threads for parallel work (default: all cores). Results do not depend on it.
    #[arg(long, global = true)]
    threads: Option<usize>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Check a campaign before it runs: every file it names parses and fits the others (the modal
    /// model against the bridge geometry, structure, coefficient tables, wind points). Writes nothing;
    /// exit status 1 when a problem is found.
    Check(check::CheckArgs),
    /// What a campaign's matrix amounts to: scenarios, chains, jobs, records and a time estimate.
    Plan {
        /// The campaign file (TOML, e.g. examples/quick.toml).
        file: PathBuf,
        /// Cores to spread the estimate over (default: this machine's).
        #[arg(long)]
        cores: Option<usize>,
        /// Print the counts and CPU-second estimates as one JSON object instead of the text summary.
        #[arg(long)]
        json: bool,
    },
    /// Write a stochastic input record (wind field or road profile) as NumPy .npy + JSON.
    Inputs {
        #[command(subcommand)]
        which: InputsCommand,
    },
    /// Build or inspect a bridge's modal model.
    Bridge {
        #[command(subcommand)]
        which: BridgeCommand,
    },
    /// The vehicle coefficient table a campaign uses on a lane (off-bridge, a lane CSV, or derived by a
    /// lane derivation file), as CSV on stdout with where it came from.
    Aero {
        /// The campaign file.
        file: PathBuf,
        /// A vehicle of the campaign by name (default: its first).
        #[arg(long)]
        vehicle: Option<String>,
        /// The lane (its table; without it, the off-bridge table).
        #[arg(long)]
        lane: Option<u32>,
    },
    /// One crossing with its time histories. Validation form (no wind): --bridge, --vehicle FILE.
    Simulate(SimulateArgs),
    /// Benchmarks that print figures.
    Bench {
        #[command(subcommand)]
        which: BenchCommand,
    },
    /// Run a whole campaign on this machine: the coordinator and a local worker, a progress bar with
    /// ETA. Running it again on the same database resumes; nothing finished is redone.
    Run(run::RunArgs),
    /// Serve a campaign to workers over gRPC. The first line on stdout is the bound address (and with
    /// --metrics-listen, the second the metrics address).
    Serve(serve::ServeArgs),
    /// Where a campaign stands: jobs by state, per-scenario progress, workers, rate and ETA.
    Status(status::StatusArgs),
    /// Stored results: η maxima per job, or with --vc the critical speed V_c per record.
    Results(results::ResultsArgs),
    /// The paper's tables and figures from a campaign database, in one folder with an index page.
    Report(report::ReportArgs),
    /// Jobs parked as failed, with their errors.
    Failed(results::FailedArgs),
    /// Put jobs parked as failed back in the queue (the running coordinator, or the next one to start,
    /// picks the request up).
    Retry(retry::RetryArgs),
    /// A consistent copy of a campaign database, also while a coordinator runs on it.
    Backup(retry::BackupArgs),
    /// Check a campaign database: SQLite's integrity and foreign-key checks, and that results, job
    /// states and critical speeds agree (exit status 1 when a problem is found).
    Verify(verify::VerifyArgs),
    /// Shell completions generated from this command line, on stdout: `wvbi completions bash >
    /// ~/.local/share/bash-completion/completions/wvbi` (zsh: a `_wvbi` file on $fpath; fish:
    /// ~/.config/fish/completions/wvbi.fish).
    Completions {
        /// The shell: bash, zsh, fish, elvish or powershell.
        #[arg(value_enum)]
        shell: clap_complete::Shell,
    },
    /// The manual page (roff) generated from this command line: `wvbi man | man -l -`, or with --out
    /// one page per command (wvbi.1, wvbi-run.1, …) for a man path.
    Man {
        /// Write wvbi.1 and a page per subcommand (wvbi-run.1, wvbi-bench-campaign.1, …) into this
        /// folder instead of printing wvbi.1.
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
    },
    /// A JSON Schema of a file format, on stdout (`wvbi schema campaign > campaign.schema.json`).
    Schema {
        /// The format: `campaign` (the campaign TOML file).
        #[arg(value_enum)]
        which: SchemaKind,
    },
    /// A worker in the benchmark's no-op mode (started by `wvbi bench farm`).
    #[command(hide = true)]
    BenchWorker {
        /// The benchmark's coordinator, `http://host:port`.
        #[arg(long)]
        coordinator: String,
        /// The benchmark campaign's token.
        #[arg(long)]
        token: String,
        /// Jobs per lease.
        #[arg(long, default_value_t = 1000)]
        batch: usize,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum SchemaKind {
    /// The campaign file (examples/paper.toml writes out every key).
    Campaign,
}

#[derive(Clone, Copy, ValueEnum)]
enum FrameArg {
    /// Generation-plane axes: along-flow û, across-flow v̂, vertical ŵ.
    Gp,
    /// Deck axes: u^x, u^y, w.
    Deck,
}

#[derive(Clone, Copy, ValueEnum)]
enum Dtype {
    F64,
    F32,
}

#[derive(Subcommand)]
enum InputsCommand {
    /// One turbulent wind record at every generated point: [3, N_p, N_t] fluctuations.
    Wind {
        /// The campaign file whose wind settings, bridge and seed define the record.
        #[arg(long)]
        campaign: PathBuf,
        /// Wind incidence angle β, degrees (90 = crosswind from the south).
        #[arg(long)]
        beta: f64,
        /// Lane of the case (its wind group follows from β; see docs/inputs.md).
        #[arg(long)]
        lane: u32,
        /// Nominal 3-s gust level U_3s, m/s.
        #[arg(long)]
        gust: f64,
        /// Record index (0, 1, …; the same index gives the same record).
        #[arg(long)]
        record: u64,
        /// The output .npy file; its parameters and node list go beside it as the same name with .json.
        #[arg(long, value_name = "FIELD.npy")]
        out: PathBuf,
        /// Axes of the written fluctuations: `gp` (generation plane û, v̂, ŵ) or `deck` (u^x, u^y, w).
        #[arg(long, value_enum, default_value = "deck")]
        frame: FrameArg,
        /// Element type of the .npy: `f64` or `f32` (half the size; the values rounded).
        #[arg(long, value_enum, default_value = "f64")]
        dtype: Dtype,
        /// Print measured against target statistics.
        #[arg(long)]
        stats: bool,
    },
    /// One two-track road record: [2, N_x] (row 0 windward, row 1 leeward).
    Road {
        /// The campaign file whose road settings and seed define the record.
        #[arg(long)]
        campaign: PathBuf,
        /// Record index (0, 1, …; the same index gives the same record).
        #[arg(long)]
        record: u64,
        /// Distance between the wheel tracks, m (default: the campaign's road.default_track_distance_m).
        #[arg(long)]
        track_distance: Option<f64>,
        /// The output .npy file; its parameters go beside it as the same name with .json.
        #[arg(long, value_name = "ROAD.npy")]
        out: PathBuf,
        /// Print measured against target statistics (variance, spectrum, track coherence).
        #[arg(long)]
        stats: bool,
    },
}

#[derive(Subcommand)]
enum BridgeCommand {
    /// Build the modal model of a bridge file (or convert a modal folder) into a native .json file.
    Build {
        /// A bridge .toml (FE model or `[simply_supported]` beam) or a modal folder (MDyn/ABAQUS text
        /// files).
        file: PathBuf,
        /// The native modal .json file to write.
        #[arg(long, value_name = "MODES.json")]
        out: PathBuf,
    },
    /// Print each mode: frequency, damping, kind, girder and where it peaks.
    Info {
        /// A native modal .json file (`wvbi bridge build` output).
        modes: PathBuf,
    },
}

#[derive(clap::Args)]
struct SimulateArgs {
    /// Campaign form: the campaign file (wind, road and vehicles from its seeds).
    #[arg(long, conflicts_with = "bridge")]
    campaign: Option<PathBuf>,
    /// Wind angle β, degrees (campaign form).
    #[arg(long, requires = "campaign")]
    beta: Option<f64>,
    /// Lane (campaign form).
    #[arg(long, requires = "campaign")]
    lane: Option<u32>,
    /// Nominal U_3s gust level, m/s (campaign form).
    #[arg(long, requires = "campaign")]
    gust: Option<f64>,
    /// Record index (campaign form).
    #[arg(long, requires = "campaign")]
    record: Option<u64>,
    /// Validation form (no wind): a modal folder (MDyn/ABAQUS text files), native .json modal file, or
    /// bridge .toml.
    #[arg(long)]
    bridge: Option<PathBuf>,
    /// A vehicle of the campaign by name (campaign form), or a vehicle TOML file (validation form).
    #[arg(long)]
    vehicle: Option<String>,
    /// Replay form: the campaign database holding the job.
    #[arg(long, requires = "job", conflicts_with_all = ["campaign", "bridge"])]
    db: Option<PathBuf>,
    /// Replay form: the job id (as `wvbi results` lists it).
    #[arg(long)]
    job: Option<u64>,
    /// Driving speed, km/h (give this or --speed-mph).
    #[arg(long, conflicts_with = "speed_mph")]
    speed_kmh: Option<f64>,
    /// Driving speed, mph (give this or --speed-kmh).
    #[arg(long)]
    speed_mph: Option<f64>,
    /// Validation form: `flat` or a file with columns x, z [, z of the second track] in metres.
    #[arg(long, default_value = "flat")]
    road: String,
    /// Validation form: time step, s (the campaign form uses [solver] dt_s).
    #[arg(long, default_value_t = 0.01)]
    dt: f64,
    /// Validation form: length of the tyre contact patch over which the road file is averaged, m
    /// (0 = point contact; the campaign form uses [solver] tyre_patch_m).
    #[arg(long, default_value_t = 0.25, allow_negative_numbers = true)]
    tyre_patch_m: f64,
    /// Validation form: how the road's rate enters the tyre dampers: `step` (the road's increment over
    /// the time step / Δt) or `slope` (slope × speed at the contact; the campaign form uses [solver]
    /// road_rate).
    #[arg(long, default_value = "step", value_parser = ["step", "slope"])]
    road_rate: String,
    /// Validation form: leave out the convective term V·φ′·q of the deck's velocity under a wheel
    /// (the campaign form uses [solver] convective).
    #[arg(long)]
    no_convective: bool,
    /// Validation form: deck x of the vehicle centroid at t = 0, m (default: the start of the deck).
    #[arg(long)]
    start_x: Option<f64>,
    /// Deck x of probes whose displacement is recorded, comma-separated.
    #[arg(long, value_delimiter = ',')]
    probe_x: Vec<String>,
    /// Time histories as CSV (required in the validation form).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write the accident ratios η_o, η_s, η_y, η_G with their times and positions as JSON to this
    /// file.
    #[arg(long, value_name = "S.json")]
    summary_json: Option<PathBuf>,
    /// Draw the crossing (tyre reactions and accident ratios against the vehicle's position, as the
    /// paper's Figs 5 and 6) to FILE.svg or FILE.png; the extension chooses the format.
    #[arg(long, value_name = "FILE.svg|png")]
    plot: Option<PathBuf>,
}

#[derive(Subcommand)]
enum BenchCommand {
    /// The coordinator alone: no-op worker processes over loopback gRPC, every result committed.
    Farm {
        /// No-op jobs to run through the coordinator (the paper's expected campaign is about 85 000).
        #[arg(long, default_value_t = 85_000)]
        jobs: u64,
        /// Worker processes.
        #[arg(long, default_value_t = 2)]
        workers: usize,
        /// Jobs per lease.
        #[arg(long, default_value_t = 1000)]
        batch: usize,
        /// Print one JSON object instead of the text summary.
        #[arg(long)]
        json: bool,
    },
    /// A real campaign (solver, inputs, coordinator, store and a local worker, as `wvbi run`) on the
    /// first K records of every scenario: wall time, simulations/s, CPU per simulation and its split,
    /// record builds, peak memory, and the extrapolation to the full record count.
    Campaign {
        /// The campaign file.
        file: PathBuf,
        /// Records per scenario run (the first ones).
        #[arg(long, default_value_t = 5)]
        records: u64,
        /// Jobs the local worker runs at once, one solver thread each (default: all cores); one
        /// local worker, in this process, as `wvbi run --workers`.
        #[arg(long)]
        workers: Option<usize>,
        /// Bound of the local worker's record memory, MiB, as `wvbi run --cache-mb`.
        #[arg(long, value_name = "MIB", default_value_t = 2048, value_parser = clap::value_parser!(u64).range(64..))]
        cache_mb: u64,
        /// Print one JSON object instead of the text summary (the figure is stored for `wvbi plan`
        /// either way).
        #[arg(long)]
        json: bool,
    },
    /// One simulation of the paper case at 50 and 20 mph on one thread.
    Simulate {
        /// Campaign file (default: the embedded examples/paper.toml).
        #[arg(long)]
        campaign: Option<PathBuf>,
        /// Runs per speed (the median is reported).
        #[arg(long, default_value_t = 5)]
        repeats: usize,
        /// Print one JSON object instead of the text summary.
        #[arg(long)]
        json: bool,
    },
    /// `wvbi results --stats` at the paper's size: the bootstrap tables on one thread, and the query
    /// on a finished database from the coordinator's stored curves and computing them.
    Stats {
        /// Runs of each timing (the median is reported).
        #[arg(long, default_value_t = 5)]
        repeats: usize,
        /// Build the benchmark's database here (a new file) and keep it, for a look with
        /// `wvbi results --db`.
        #[arg(long)]
        db: Option<PathBuf>,
        /// Print one JSON object instead of the text summary.
        #[arg(long)]
        json: bool,
    },
    /// `wvbi report` at the paper's size: every table and figure of a finished synthetic campaign of
    /// 120 scenarios × 100 records, on one thread.
    Report {
        /// Reports to time (the median is reported).
        #[arg(long, default_value_t = 3)]
        repeats: usize,
        /// Keep the last report in this folder.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print one JSON object instead of the text summary.
        #[arg(long)]
        json: bool,
    },
    /// Stochastic inputs of the paper's case on one thread.
    Inputs {
        /// Campaign file (default: the embedded examples/paper.toml).
        #[arg(long)]
        campaign: Option<PathBuf>,
        /// Further records to time.
        #[arg(long, default_value_t = 10)]
        records: usize,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
}

/// Runs the command line: parses, sets up logging, dispatches, and reports an error with status 1.
pub fn main() {
    let cli = Cli::parse();
    // `serve` logs workers coming and going; the other commands only warnings (and `run` a progress bar).
    // sqlx warns of every statement over 1 s; reading a large campaign's results legitimately takes
    // longer, so its per-query timing is not a warning a user should see (WVBI_LOG=sqlx::query=warn).
    let default_filter = if matches!(cli.command, Command::Serve(_)) {
        "warn,sqlx::query=error,wvbi_coordinator=info"
    } else {
        "warn,sqlx::query=error"
    };
    let log_format = match &cli.command {
        Command::Serve(a) => a.log_format,
        Command::Run(a) => a.log_format,
        _ => wvbi_worker::logging::LogFormat::Text,
    };
    wvbi_worker::logging::init(log_format, default_filter);
    if let Err(e) = run(cli) {
        // A closed pipe (`wvbi results | head`) is not an error.
        if e.chain().any(|c| {
            c.downcast_ref::<std::io::Error>()
                .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
        }) {
            return;
        }
        wvbi_worker::error!("{e:#}");
        std::process::exit(1);
    }
}

/// The name prefix of the threads of the global rayon pool (the parallel parts of the inputs and the
/// bootstrap), by which `wvbi bench campaign` finds their CPU time.
pub const RAYON_THREAD_PREFIX: &str = "wvbi-rayon-";

fn run(cli: Cli) -> Result<()> {
    // The pool is named (without a name its threads take the name of the thread that first used it).
    let mut pool =
        rayon::ThreadPoolBuilder::new().thread_name(|i| format!("{RAYON_THREAD_PREFIX}{i}"));
    if let Some(n) = cli.threads {
        pool = pool.num_threads(n.max(1));
    }
    if let Err(e) = pool.build_global() {
        // Only --threads needs this pool; without it a pool already in place will do.
        if cli.threads.is_some() {
            return Err(e.into());
        }
    }
    match cli.command {
        Command::Inputs {
            which:
                InputsCommand::Wind {
                    campaign,
                    beta,
                    lane,
                    gust,
                    record,
                    out,
                    frame,
                    dtype,
                    stats,
                },
        } => inputs::wind(&inputs::WindArgs {
            campaign,
            beta,
            lane,
            gust,
            record,
            out,
            frame: match frame {
                FrameArg::Gp => Frame::Gp,
                FrameArg::Deck => Frame::Deck,
            },
            f32: matches!(dtype, Dtype::F32),
            stats,
        }),
        Command::Inputs {
            which:
                InputsCommand::Road {
                    campaign,
                    record,
                    track_distance,
                    out,
                    stats,
                },
        } => inputs::road(&inputs::RoadArgs {
            campaign,
            record,
            track_distance,
            out,
            stats,
        }),
        Command::Check(a) => check::check(a),
        Command::Plan { file, cores, json } => plan::plan(&file, cores, json),
        Command::Aero {
            file,
            vehicle,
            lane,
        } => aero(&file, vehicle.as_deref(), lane),
        Command::Bridge {
            which: BridgeCommand::Build { file, out },
        } => bridge::build(&file, &out),
        Command::Bridge {
            which: BridgeCommand::Info { modes },
        } => bridge::info(&modes),
        Command::Simulate(a) if a.job.is_some() => {
            let plot = a
                .plot
                .as_deref()
                .map(simulate_plot::PlotTarget::new)
                .transpose()?;
            simulate::replay(
                a.db,
                a.job.unwrap_or(0),
                a.out.as_deref(),
                a.summary_json.as_deref(),
                plot.as_ref(),
            )
        }
        Command::Simulate(a) => {
            let plot = a
                .plot
                .as_deref()
                .map(simulate_plot::PlotTarget::new)
                .transpose()?;
            let Some(vehicle) = a.vehicle else {
                anyhow::bail!("give --vehicle (a campaign vehicle's name, or a vehicle file)");
            };
            let speed_mps = match (a.speed_kmh, a.speed_mph) {
                (Some(k), None) => k / 3.6,
                (None, Some(m)) => m * 0.447_04,
                _ => anyhow::bail!("give the driving speed with --speed-kmh or --speed-mph"),
            };
            let probes = a
                .probe_x
                .iter()
                .map(|p| {
                    p.parse::<f64>()
                        .map_err(|_| anyhow::anyhow!("--probe-x `{p}`: not a number"))
                })
                .collect::<Result<Vec<f64>>>()?;
            if let Some(campaign) = a.campaign {
                let (Some(beta), Some(lane), Some(gust), Some(record)) =
                    (a.beta, a.lane, a.gust, a.record)
                else {
                    anyhow::bail!("the campaign form needs --beta, --lane, --gust and --record");
                };
                return simulate::campaign(&simulate::CampaignArgs {
                    campaign,
                    beta,
                    lane,
                    gust,
                    record,
                    vehicle,
                    speed_mps,
                    probes,
                    probe_names: a.probe_x,
                    out: a.out,
                    summary: a.summary_json,
                    plot,
                });
            }
            let Some(bridge) = a.bridge else {
                anyhow::bail!("give --campaign (campaign form) or --bridge (validation form)")
            };
            let Some(out) = a.out else {
                anyhow::bail!("the validation form needs --out HIST.csv")
            };
            let bridge_start = bridge::load_modal(&bridge)?.girders[0].x[0];
            simulate::validation(&simulate::ValidationArgs {
                bridge,
                vehicle: PathBuf::from(vehicle),
                speed_mps,
                road: (a.road != "flat").then(|| PathBuf::from(&a.road)),
                dt: a.dt,
                tyre_patch_m: a.tyre_patch_m,
                road_rate: if a.road_rate == "slope" {
                    wvbi_core::solver::RoadRate::Slope
                } else {
                    wvbi_core::solver::RoadRate::Step
                },
                convective: !a.no_convective,
                start_x: a.start_x.unwrap_or(bridge_start),
                probes,
                probe_names: a.probe_x,
                out,
                summary: a.summary_json,
                plot,
            })
        }
        Command::Bench {
            which:
                BenchCommand::Campaign {
                    file,
                    records,
                    workers,
                    cache_mb,
                    json,
                },
        } => campaign_bench::bench_campaign(
            &file,
            records,
            run::Local {
                threads: workers
                    .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
                    .max(1),
                cache_mb,
            },
            json,
        ),
        Command::Bench {
            which:
                BenchCommand::Simulate {
                    campaign,
                    repeats,
                    json,
                },
        } => bench::simulate(&bench_campaign(campaign)?, repeats.max(1), json),
        Command::Bench {
            which:
                BenchCommand::Inputs {
                    campaign,
                    records,
                    json,
                },
        } => bench::inputs(&bench_campaign(campaign)?, records.max(1), json),
        Command::Bench {
            which:
                BenchCommand::Farm {
                    jobs,
                    workers,
                    batch,
                    json,
                },
        } => bench_farm::bench_farm(jobs.max(1), workers, batch.max(1), json),
        Command::Bench {
            which: BenchCommand::Stats { repeats, db, json },
        } => bench_stats::bench_stats(repeats.max(1), db, json),
        Command::Bench {
            which: BenchCommand::Report { repeats, out, json },
        } => bench_report::bench_report(repeats.max(1), out, json),
        Command::BenchWorker {
            coordinator,
            token,
            batch,
        } => bench_farm::bench_worker(coordinator, token, batch),
        Command::Completions { shell } => {
            let mut buf = Vec::new();
            clap_complete::generate(shell, &mut Cli::command(), "wvbi", &mut buf);
            output::bytes(&buf);
            Ok(())
        }
        Command::Man { out } => man(out),
        Command::Schema {
            which: SchemaKind::Campaign,
        } => schema::print_campaign(),
        Command::Run(a) => run::run(a),
        Command::Serve(a) => serve::serve(a),
        Command::Status(a) => status::status(a),
        Command::Results(a) => results::results(a),
        Command::Report(a) => report::report(a),
        Command::Failed(a) => results::failed(a),
        Command::Retry(a) => retry::retry(a),
        Command::Backup(a) => retry::backup(a),
        Command::Verify(a) => verify::verify(a),
    }
}

/// `wvbi man [--out DIR]`.
fn man(out: Option<PathBuf>) -> Result<()> {
    let cmd = Cli::command();
    match out {
        None => {
            let mut buf = Vec::new();
            clap_mangen::Man::new(cmd).render(&mut buf)?;
            output::bytes(&buf);
        }
        Some(dir) => {
            std::fs::create_dir_all(&dir)
                .map_err(|e| anyhow::anyhow!("--out {}: {e}", dir.display()))?;
            clap_mangen::generate_to(cmd, &dir)
                .map_err(|e| anyhow::anyhow!("--out {}: {e}", dir.display()))?;
            eprintln!("manual pages written to {}", dir.display());
        }
    }
    Ok(())
}

/// The campaign a benchmark runs: the given file, or the embedded paper campaign.
fn bench_campaign(path: Option<PathBuf>) -> Result<wvbi_core::Campaign> {
    Ok(match path {
        Some(p) => inputs::load_campaign(&p)?,
        None => wvbi_core::CampaignSources::embedded_paper().build()?,
    })
}

/// `wvbi aero FILE [--vehicle V] [--lane N]`.
fn aero(file: &std::path::Path, vehicle: Option<&str>, lane: Option<u32>) -> Result<()> {
    let c = inputs::load_campaign(file)?;
    let v = match vehicle {
        Some(name) => c.vehicle(name)?,
        None => c
            .vehicles
            .first()
            .ok_or_else(|| anyhow::anyhow!("{}: no vehicles", file.display()))?,
    };
    let entry = c
        .spec
        .vehicles
        .iter()
        .find(|e| e.name == v.name)
        .ok_or_else(|| anyhow::anyhow!("vehicle {} has no entry", v.name))?;
    let off_bridge = entry
        .aero_table
        .clone()
        .unwrap_or_else(|| "the shipped generic high-sided table (a substitute)".into());
    let (table, source) = match lane {
        None => (&v.aero, format!("off-bridge table: {off_bridge}")),
        Some(l) => {
            c.bridge.lane(l)?;
            let lt = entry.lane_aero_tables.iter().find(|t| t.lane == l);
            let source = match lt {
                Some(t) if t.file.is_some() => {
                    format!("lane {l}: {}", t.file.clone().unwrap_or_default())
                }
                Some(t) => format!(
                    "lane {l}: derived from the off-bridge table ({off_bridge}) by {}",
                    t.derive.clone().unwrap_or_default()
                ),
                None => format!("lane {l}: no lane table, the off-bridge table ({off_bridge})"),
            };
            (v.aero_for(l), source)
        }
    };
    let text = table.to_csv(&format!("{}, vehicle {}: {source}", file.display(), v.name));
    output::bytes(text.as_bytes());
    Ok(())
}

#[cfg(test)]
mod tests {
    // Test code: a failure is a test failure.
    #![allow(clippy::unwrap_used, clippy::expect_used)]

    use clap::CommandFactory;

    /// Every argument of `cmd` and its subcommands with no help text, as `wvbi sub --arg`.
    fn undocumented(cmd: &clap::Command, path: &str, out: &mut Vec<String>) {
        for a in cmd.get_arguments() {
            let id = a.get_id().as_str();
            if id == "help" || id == "version" {
                continue;
            }
            if a.get_help().is_none_or(|h| h.to_string().trim().is_empty()) {
                let name = a
                    .get_long()
                    .map_or_else(|| format!("<{id}>"), |l| format!("--{l}"));
                out.push(format!("{path} {name}"));
            }
        }
        for sub in cmd.get_subcommands() {
            if sub.get_name() == "help" {
                continue;
            }
            undocumented(sub, &format!("{path} {}", sub.get_name()), out);
        }
    }

    #[test]
    fn every_argument_has_help() {
        let cmd = super::Cli::command();
        cmd.clone().debug_assert();
        let mut missing = Vec::new();
        undocumented(&cmd, "wvbi", &mut missing);
        assert!(
            missing.is_empty(),
            "arguments without help text:\n  {}",
            missing.join("\n  ")
        );
    }
}
