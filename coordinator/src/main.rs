//! `wvbi`: the command line of the wind–vehicle–bridge interaction campaign system.

mod bench;
mod inputs;
mod npy;

use std::path::PathBuf;

use anyhow::Result;
use clap::{Parser, Subcommand, ValueEnum};
use wvbi_core::wind::Frame;
use wvbi_core::Campaign;

/// The paper's campaign, embedded so that benchmarks run anywhere.
const PAPER_CAMPAIGN: &str = include_str!("../../examples/paper.toml");
const ORWELL_BRIDGE: &str = include_str!("../../examples/orwell.toml");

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
    /// Write a stochastic input record (wind field or road profile) as NumPy .npy + JSON.
    Inputs {
        #[command(subcommand)]
        which: InputsCommand,
    },
    /// Benchmarks that print figures.
    Bench {
        #[command(subcommand)]
        which: BenchCommand,
    },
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
        /// Record index.
        #[arg(long)]
        record: u64,
        #[arg(long)]
        out: PathBuf,
        #[arg(long, value_enum, default_value = "deck")]
        frame: FrameArg,
        #[arg(long, value_enum, default_value = "f64")]
        dtype: Dtype,
        /// Print measured against target statistics.
        #[arg(long)]
        stats: bool,
    },
    /// One two-track road record: [2, N_x] (row 0 windward, row 1 leeward).
    Road {
        #[arg(long)]
        campaign: PathBuf,
        #[arg(long)]
        record: u64,
        /// Distance between the wheel tracks, m (default: the campaign's road.default_track_distance_m).
        #[arg(long)]
        track_distance: Option<f64>,
        #[arg(long)]
        out: PathBuf,
        #[arg(long)]
        stats: bool,
    },
}

#[derive(Subcommand)]
enum BenchCommand {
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

fn main() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("WVBI_LOG")
                .unwrap_or_else(|_| "warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    if let Err(e) = run(Cli::parse()) {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

fn run(cli: Cli) -> Result<()> {
    if let Some(n) = cli.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n.max(1))
            .build_global()?;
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
        Command::Bench {
            which:
                BenchCommand::Inputs {
                    campaign,
                    records,
                    json,
                },
        } => {
            let c = match campaign {
                Some(p) => inputs::load_campaign(&p)?,
                None => Campaign::from_texts(
                    "examples/paper.toml",
                    PAPER_CAMPAIGN,
                    "examples/orwell.toml",
                    ORWELL_BRIDGE,
                )?,
            };
            bench::inputs(&c, records.max(1), json)
        }
    }
}
