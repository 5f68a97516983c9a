//! The `harness` command line: parses and dispatches only; the work lives in the crates.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use generator::pool::{generate_dataset, PoolOptions, Shard, WorkerCommand};

/// hgbench: learned 3D multi-material MPM, from dataset to benchmark.
#[derive(Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Generate a dataset: random obstacle scenes simulated with Taichi MLS-MPM, to HDF5.
    /// Resumable: rerun the same command after an interruption.
    Dataset {
        #[arg(long, default_value = "configs/dataset/quick.toml")]
        config: PathBuf,
        /// Output folder [default: data/<config name>]
        #[arg(long)]
        out: Option<PathBuf>,
        /// Worker processes [default: one per core]
        #[arg(long)]
        jobs: Option<usize>,
        /// Only this slice of the scenes, K/N with K from 0 (cluster array jobs)
        #[arg(long)]
        shard: Option<Shard>,
    },
    /// (internal) One dataset worker process, driven over stdin/stdout by `dataset`.
    #[command(hide = true)]
    DatasetWorker {
        #[arg(long)]
        config: PathBuf,
        #[arg(long)]
        out: PathBuf,
    },
    /// Export a dataset to another tool's layout.
    Export {
        /// Dataset folder (with manifest.json)
        #[arg(long)]
        dataset: PathBuf,
        #[arg(long)]
        out: PathBuf,
        #[arg(long, value_enum, default_value = "lagrangebench")]
        format: ExportFormat,
    },
    /// Print what a scene file holds.
    Inspect { scene: PathBuf },
    /// Benchmarks.
    Bench {
        #[command(subcommand)]
        which: Bench,
    },
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum ExportFormat {
    Lagrangebench,
}

#[derive(Subcommand)]
enum Bench {
    /// MPM CPU seconds per frame (one worker) at ~3.6k and ~40k particles.
    Generator {
        #[arg(long, default_value = "configs/dataset/paper.toml")]
        config: PathBuf,
        #[arg(long, default_value_t = 2)]
        scenes: usize,
        #[arg(long, default_value_t = 150)]
        frames: usize,
        #[arg(long, default_value_t = 60)]
        frames_large: usize,
        /// Where the JSON and markdown results go
        #[arg(long, default_value = "results/bench")]
        out: PathBuf,
    },
}

fn main() {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_env("HGBENCH_LOG").unwrap_or_else(|_| "warn".into()))
        .with_writer(std::io::stderr)
        .init();
    if let Err(e) = run(Cli::parse()) {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Dataset { config, out, jobs, shard } => {
            let worker = WorkerCommand {
                program: std::env::current_exe().context("cannot find the harness executable")?,
                args: vec!["dataset-worker".into()],
            };
            let opts = PoolOptions { config_path: config, out_dir: out, jobs: jobs.unwrap_or_else(cores), shard, worker };
            let s = generate_dataset(&opts)?;
            eprintln!(
                "{}: {} scenes generated, {} already there; {:.1} s wall, {:.3} CPU-s per frame",
                s.out_dir.display(),
                s.generated,
                s.already_done,
                s.wall_seconds,
                s.cpu_seconds / s.simulated_frames.max(1) as f64
            );
            if s.manifest_written {
                eprintln!("dataset complete: {}", s.out_dir.join(dataset::manifest::MANIFEST_FILE).display());
            } else {
                eprintln!("{} scenes of the dataset still missing (other shards?); rerun to finish", s.missing);
            }
            Ok(())
        }
        Command::DatasetWorker { config, out } => Ok(generator::worker::run_worker(&config, &out)?),
        Command::Export { dataset, out, format: ExportFormat::Lagrangebench } => {
            dataset::export::export_lagrangebench(&dataset, &out)?;
            eprintln!("wrote {}", out.display());
            Ok(())
        }
        Command::Inspect { scene } => {
            print!("{}: {}", scene.display(), dataset::Scene::read(&scene)?.summary());
            Ok(())
        }
        Command::Bench { which: Bench::Generator { config, scenes, frames, frames_large, out } } => {
            let (paper, _) = generator::DatasetConfig::load(&config)?;
            let opts = generator::bench::BenchOptions { scenes, frames_small: frames, frames_large, workers: cores() };
            let result = generator::bench::bench_generator(&paper, &opts, |line| eprintln!("{line}"))?;
            std::fs::create_dir_all(&out).with_context(|| format!("{}: cannot create", out.display()))?;
            let json = out.join("generator.json");
            std::fs::write(&json, serde_json::to_string_pretty(&result)?).with_context(|| format!("{}", json.display()))?;
            let md = result.markdown();
            std::fs::write(out.join("generator.md"), &md)?;
            println!("{md}");
            Ok(())
        }
    }
}
