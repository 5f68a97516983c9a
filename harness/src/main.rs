//! The `harness` command line: parses and dispatches only; the work lives in the crates.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use dataset::config_file::ConfigFile;
use generator::pool::{PoolOptions, Shard, WorkerCommand, generate_dataset};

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
    /// Export a dataset to another tool's layout (lagrangebench), or one scene or rollout file
    /// as a VTK time series that ParaView opens (vtk).
    Export {
        /// Dataset folder (with manifest.json), for lagrangebench
        #[arg(long, required_if_eq("format", "lagrangebench"))]
        dataset: Option<PathBuf>,
        /// Scene or rollout file, for vtk
        #[arg(long, required_if_eq("format", "vtk"))]
        scene: Option<PathBuf>,
        #[arg(long)]
        out: PathBuf,
        #[arg(long, value_enum, default_value = "lagrangebench")]
        format: ExportFormat,
        /// vtk: every N-th frame
        #[arg(long, default_value_t = 1)]
        every: usize,
    },
    /// Print what a scene file holds.
    Inspect { scene: PathBuf },
    /// Compare a trained model's training loss with its evaluation on the same frames: the
    /// one-step error, then the loss without noise or jitter, with HGN's grid jitter, with the
    /// budget's input noise, and with both (CSV on stdout, means on stderr).
    LossGap {
        /// Checkpoint folder (a run's best/ or last/)
        #[arg(long)]
        model: PathBuf,
        /// Dataset folder (with manifest.json)
        #[arg(long, default_value = "data/quick")]
        dataset: PathBuf,
        /// Training budget whose noise to apply
        #[arg(long, default_value = "configs/train/bench-quick.toml")]
        budget: PathBuf,
        /// The first N training scenes
        #[arg(long, default_value_t = 2)]
        scenes: usize,
        /// Every N-th frame
        #[arg(long, default_value_t = 10)]
        stride: usize,
    },
    /// Train a learned simulator (HGN, HGN-small, GNS) on a dataset. Resumable: rerun the same
    /// command after an interruption (Ctrl-C saves a checkpoint first).
    Train {
        /// Model config
        #[arg(long, default_value = "configs/model/hgn.toml")]
        config: PathBuf,
        /// Training budget: steps, learning rates, evaluation cadence
        #[arg(long, default_value = "configs/train/quick.toml")]
        budget: PathBuf,
        /// Dataset folder (with manifest.json)
        #[arg(long, default_value = "data/quick")]
        dataset: PathBuf,
        /// Run folder [default: results/runs/<dataset name>/<model name>]
        #[arg(long)]
        out: Option<PathBuf>,
        #[command(flatten)]
        compute: Compute,
        /// Stop (with a checkpoint) after this many steps in this session
        #[arg(long)]
        stop_after: Option<u64>,
    },
    /// Roll a trained model out on a scene (the paper's Algorithm 1), to a scene file.
    Rollout {
        /// Checkpoint folder (e.g. results/runs/quick/hgn/best) or stem of model.{json,safetensors}
        #[arg(long)]
        checkpoint: PathBuf,
        /// Ground-truth scene: its first m + 1 frames start the rollout
        #[arg(long)]
        scene: PathBuf,
        #[arg(long)]
        out: PathBuf,
        /// Frames in all [default: the scene's]
        #[arg(long)]
        frames: Option<usize>,
        #[command(flatten)]
        compute: Compute,
    },
    /// Accuracy of a trained model on a split: one-step and rollout MSE, MSE at horizons 1-100,
    /// Sinkhorn divergence, kinetic-energy error, and whether each rollout survived.
    Evaluate {
        /// Checkpoint folder (e.g. results/runs/quick/hgn/best) or stem of model.{json,safetensors}
        #[arg(long)]
        checkpoint: PathBuf,
        #[arg(long, default_value = "data/quick")]
        dataset: PathBuf,
        #[arg(long, value_enum, default_value = "valid")]
        split: SplitArg,
        /// At most this many scenes
        #[arg(long, default_value_t = 5)]
        scenes: usize,
        /// One-step MSE over every N-th frame
        #[arg(long, default_value_t = 1)]
        frame_stride: usize,
        /// Where the JSON and markdown go [default: beside the checkpoint]
        #[arg(long)]
        out: Option<PathBuf>,
        #[command(flatten)]
        compute: Compute,
    },
    /// (internal) Time one model on one dataset, for `bench models`.
    #[command(hide = true)]
    BenchProbe {
        #[arg(long)]
        model: PathBuf,
        #[arg(long)]
        dataset: PathBuf,
        #[arg(long)]
        scenes: usize,
        #[arg(long)]
        stride: usize,
        #[arg(long)]
        seconds_per_phase: f64,
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        compute: Compute,
    },
    /// Benchmarks.
    Bench {
        #[command(subcommand)]
        which: Bench,
    },
}

#[derive(clap::Args, Clone)]
struct Compute {
    /// cpu, cuda, cuda:N or auto
    #[arg(long, default_value = "cpu")]
    device: String,
    /// Threads for libtorch and graph building [default: one per core]
    #[arg(long)]
    threads: Option<usize>,
}

impl Compute {
    fn setup(&self) -> Result<models::Device> {
        models::runtime::set_threads(self.threads.unwrap_or_else(cores));
        models::runtime::parse_device(&self.device).map_err(anyhow::Error::msg)
    }
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum SplitArg {
    Train,
    Valid,
    Test,
}

impl SplitArg {
    fn split(self) -> dataset::Split {
        match self {
            SplitArg::Train => dataset::Split::Train,
            SplitArg::Valid => dataset::Split::Valid,
            SplitArg::Test => dataset::Split::Test,
        }
    }
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum ExportFormat {
    Lagrangebench,
    Vtk,
}

#[derive(Subcommand)]
enum Bench {
    /// The whole study from a bench config: datasets, training, accuracy, timing, the solver
    /// comparison, the speed/accuracy sweep, scaling, stability, then results/<name>/REPORT.md.
    /// Resumable: rerun the same command after an interruption.
    Run {
        #[arg(long, default_value = "configs/bench/quick.toml")]
        config: PathBuf,
        /// Results root: the study writes <results>/<config name>/
        #[arg(long, default_value = "results")]
        results: PathBuf,
        /// Datasets root: each dataset goes to <data>/<dataset name>/
        #[arg(long, default_value = "data")]
        data: PathBuf,
        /// Dataset worker processes [default: one per core]
        #[arg(long)]
        jobs: Option<usize>,
        #[command(flatten)]
        compute: Compute,
    },
    /// Redraw a study's figures and REPORT.md from its saved stage results (no recomputing).
    Figures {
        /// The study's folder, e.g. results/quick
        #[arg(long, default_value = "results/quick")]
        results: PathBuf,
    },
    /// MPM CPU seconds per frame (one worker) at ~3.6k particles and at 10x the groups.
    Generator {
        #[arg(long, default_value = "configs/dataset/paper.toml")]
        config: PathBuf,
        #[arg(long, default_value_t = 2)]
        scenes: usize,
        #[arg(long, default_value_t = 150)]
        frames: usize,
        #[arg(long, default_value_t = 60)]
        frames_large: usize,
        /// The large case has this many times the paper's groups (10: ~31k particles)
        #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u32).range(1..=100))]
        large_factor: u32,
        /// Where the JSON and markdown results go
        #[arg(long, default_value = "results/bench")]
        out: PathBuf,
    },
    /// The solver's physics checks (heap angles, incline, penetration, water at rest, dam-break
    /// clumping, angular momentum, snow's rebound) over a longer simulated time than the tests.
    Physics {
        /// Simulated seconds per scene (the tests use 1)
        #[arg(long, default_value_t = 3.0)]
        seconds: f32,
        /// Where the JSON and markdown results go
        #[arg(long, default_value = "results/bench")]
        out: PathBuf,
    },
    /// HGN, HGN-small and GNS (and the ghost-particle GNS on obstacle scenes): inference and
    /// training ms per frame, peak memory, achieved GFLOP/s against the machine's matmul.
    Models {
        /// Dataset without obstacles (HGN, HGN-small, GNS)
        #[arg(long, default_value = "data/quick-no-obstacles")]
        no_obstacles: PathBuf,
        /// Dataset with obstacles (adds GNS with ghost particles)
        #[arg(long, default_value = "data/quick")]
        obstacles: PathBuf,
        /// Folder of the model configs
        #[arg(long, default_value = "configs/model")]
        models: PathBuf,
        /// Validation (inference) and training scenes per dataset
        #[arg(long, default_value_t = 5)]
        scenes: usize,
        /// Time every N-th frame (from frame m)
        #[arg(long, default_value_t = 25)]
        stride: usize,
        /// Stop timing a phase (inference, training) of a model after this long, once it has 3 frames
        #[arg(long, default_value_t = 120.0)]
        seconds_per_phase: f64,
        #[arg(long, default_value = "results/bench")]
        out: PathBuf,
        #[command(flatten)]
        compute: Compute,
    },
}

fn main() {
    models::runtime::with_allocator_tunables();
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

/// A benchmark's result as `<out>/<stem>.json` and `<out>/<stem>.md`; the markdown also to stdout.
fn write_bench(out: &Path, stem: &str, json_text: &str, md: &str) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("{}: cannot create", out.display()))?;
    let json = out.join(format!("{stem}.json"));
    std::fs::write(&json, json_text).with_context(|| format!("{}", json.display()))?;
    let md_path = out.join(format!("{stem}.md"));
    std::fs::write(&md_path, md).with_context(|| format!("{}", md_path.display()))?;
    println!("{md}");
    Ok(())
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Dataset {
            config,
            out,
            jobs,
            shard,
        } => {
            let worker = WorkerCommand {
                program: std::env::current_exe().context("cannot find the harness executable")?,
                args: vec!["dataset-worker".into()],
            };
            let opts = PoolOptions {
                config_path: config,
                out_dir: out,
                jobs: jobs.unwrap_or_else(cores),
                shard,
                worker,
            };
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
                eprintln!(
                    "dataset complete: {}",
                    s.out_dir.join(dataset::manifest::MANIFEST_FILE).display()
                );
            } else {
                eprintln!(
                    "{} scenes of the dataset still missing (other shards?); rerun to finish",
                    s.missing
                );
            }
            Ok(())
        }
        Command::DatasetWorker { config, out } => Ok(generator::worker::run_worker(&config, &out)?),
        Command::Export {
            dataset,
            scene,
            out,
            format,
            every,
        } => {
            match format {
                ExportFormat::Lagrangebench => {
                    let dataset = dataset.context("--dataset is required for lagrangebench")?;
                    dataset::export::export_lagrangebench(&dataset, &out)?;
                }
                ExportFormat::Vtk => {
                    let path = scene.context("--scene is required for vtk")?;
                    let name = path
                        .file_stem()
                        .map_or("scene".into(), |s| s.to_string_lossy().to_string());
                    let files = dataset::vtk::export_vtk(&dataset::Scene::read(&path)?, &name, &out, every)?;
                    eprintln!("{} files", files.len());
                }
            }
            eprintln!("wrote {}", out.display());
            Ok(())
        }
        Command::Inspect { scene } => {
            print!("{}: {}", scene.display(), dataset::Scene::read(&scene)?.summary());
            Ok(())
        }
        Command::LossGap {
            model,
            dataset,
            budget,
            scenes,
            stride,
        } => loss_gap(&model, &dataset, &budget, scenes, stride),
        Command::Train {
            config,
            budget,
            dataset,
            out,
            compute,
            stop_after,
        } => {
            let device = compute.setup()?;
            let model = models::ModelConfig::load(&config)?;
            let budget = models::TrainConfig::load(&budget)?;
            let name = dataset::Manifest::read(&dataset)?.name;
            let out = out.unwrap_or_else(|| PathBuf::from("results/runs").join(name).join(&model.name));
            let opts = models::train::TrainOptions {
                device,
                progress: true,
                stop_after,
                check_memory: true,
            };
            let outcome = models::train::train(model, budget, &dataset, &out, &opts)?;
            let s = &outcome.state;
            if let Some(m) = &outcome.memory {
                eprintln!(
                    "training memory: about {:.2} GiB per step (measured at {} sizes)",
                    m.predicted_gib(),
                    m.measured.len()
                );
            }
            let what = if outcome.finished {
                "finished"
            } else if outcome.interrupted {
                "interrupted"
            } else {
                "stopped"
            };
            eprintln!(
                "{what} at step {} ({:.1} steps/s); best validation one-step MSE {} at step {}; {}",
                s.step,
                s.step as f64 / s.train_seconds.max(1e-9),
                s.best_valid.map_or("-".into(), |v| format!("{v:.4e}")),
                s.best_step.map_or("-".into(), |v| v.to_string()),
                out.display()
            );
            Ok(())
        }
        Command::Rollout {
            checkpoint,
            scene,
            out,
            frames,
            compute,
        } => {
            let device = compute.setup()?;
            let model = models::LearnedSimulator::load(&checkpoint, device)?;
            let truth = dataset::Scene::read(&scene)?;
            let m = model.config.history;
            let frames = frames.unwrap_or(truth.header.frames);
            anyhow::ensure!(
                truth.header.frames > m,
                "{}: {} frames, a rollout starts from {}",
                scene.display(),
                truth.header.frames,
                m + 1
            );
            let statics = models::SceneStatics::of(&truth);
            let initial: Vec<&[f32]> = (0..=m).map(|t| truth.frame(t)).collect();
            let start = models::History::from_frames(&initial);
            models::memory::check_inference(&model, &statics, &start, None).map_err(anyhow::Error::msg)?;
            let r = models::rollout::rollout(&model, &statics, &initial, frames, Default::default());
            models::rollout::rollout_scene(&truth, &r, &model.config.name).write(&out)?;
            let ms = 1e3 * r.step_seconds.iter().sum::<f64>() / r.step_seconds.len().max(1) as f64;
            match &r.blow_up {
                None => {
                    eprintln!("{}: {} frames, {ms:.1} ms per frame", out.display(), r.frames);
                    Ok(())
                }
                Some(b) => anyhow::bail!(
                    "rollout stopped: {b}; the {} good frames before it are in {}",
                    r.frames,
                    out.display()
                ),
            }
        }
        Command::Evaluate {
            checkpoint,
            dataset,
            split,
            scenes,
            frame_stride,
            out,
            compute,
        } => {
            let device = compute.setup()?;
            let model = models::LearnedSimulator::load(&checkpoint, device)?;
            let opts = eval::accuracy::AccuracyOptions {
                split: split.split(),
                scenes,
                frame_stride,
                ..Default::default()
            };
            let result = eval::accuracy::accuracy(&model, &dataset, &opts)?;
            let beside = if checkpoint.is_dir() {
                checkpoint.clone()
            } else {
                checkpoint.parent().unwrap_or(Path::new(".")).to_path_buf()
            };
            let out = out.unwrap_or(beside);
            std::fs::create_dir_all(&out).with_context(|| format!("{}: cannot create", out.display()))?;
            let name = format!("accuracy-{}-{}", result.dataset, result.split);
            std::fs::write(out.join(format!("{name}.json")), serde_json::to_string_pretty(&result)?)?;
            let md = result.markdown();
            std::fs::write(out.join(format!("{name}.md")), &md)?;
            println!("{md}");
            Ok(())
        }
        Command::BenchProbe {
            model,
            dataset,
            scenes,
            stride,
            seconds_per_phase,
            out,
            compute,
        } => {
            let device = compute.setup()?;
            let config = models::ModelConfig::load(&model)?;
            let threads = compute.threads.unwrap_or_else(cores);
            let opts = eval::probe::ProbeOptions {
                scenes,
                stride,
                device,
                threads,
                train: true,
                seconds_per_phase,
            };
            let result = eval::probe::probe(config, &dataset, &opts)?;
            std::fs::write(&out, serde_json::to_string_pretty(&result)?)
                .with_context(|| format!("{}", out.display()))?;
            Ok(())
        }
        Command::Bench {
            which:
                Bench::Models {
                    no_obstacles,
                    obstacles,
                    models: dir,
                    scenes,
                    stride,
                    seconds_per_phase,
                    out,
                    compute,
                },
        } => {
            let device = compute.setup()?;
            let threads = compute.threads.unwrap_or_else(cores);
            for data in [&no_obstacles, &obstacles] {
                dataset::Manifest::read(data)?; // a missing dataset fails here, before any timing
            }
            let configs: Vec<PathBuf> = ["hgn", "hgn-small", "gns", "gns-ghost"]
                .iter()
                .map(|n| dir.join(format!("{n}.toml")))
                .collect();
            let cases = eval::bench_models::cases(&no_obstacles, &obstacles, &configs)?;
            let gflops = eval::matmul::matmul_gflops(2048, 5, device);
            eprintln!("matmul 2048^3 on {threads} threads: {gflops:.0} GFLOP/s");
            let opts = eval::bench_models::BenchOptions {
                cases,
                scenes,
                stride,
                seconds_per_phase,
                threads,
                device: compute.device.clone(),
                exe: std::env::current_exe().context("cannot find the harness executable")?,
                out_dir: out.join("probes"),
            };
            let bench = eval::bench_models::run(&opts, gflops, |l| eprintln!("{l}"));
            eval::bench_models::write(&bench, &out)?;
            println!("{}", bench.markdown());
            Ok(())
        }
        Command::Bench {
            which:
                Bench::Run {
                    config,
                    results,
                    data,
                    jobs,
                    compute,
                },
        } => {
            let device = compute.setup()?;
            let opts = study::StudyOptions {
                config,
                results_root: results,
                data_root: data,
                exe: std::env::current_exe().context("cannot find the harness executable")?,
                threads: compute.threads.unwrap_or_else(cores),
                jobs: jobs.unwrap_or_else(cores),
                device,
                device_arg: compute.device.clone(),
            };
            let report = study::run(opts)?;
            println!("{}", report.display());
            Ok(())
        }
        Command::Bench {
            which: Bench::Figures { results },
        } => {
            anyhow::ensure!(
                results.join("stages").is_dir(),
                "{}: no stage results here (run `make bench` first)",
                results.display()
            );
            let report = study::report::write(&results)?;
            println!("{}", report.display());
            Ok(())
        }
        Command::Bench {
            which: Bench::Physics { seconds, out },
        } => {
            anyhow::ensure!(
                seconds.is_finite() && (0.1..=60.0).contains(&seconds),
                "--seconds must be in [0.1, 60], got {seconds}"
            );
            let checks =
                generator::physics::checks(seconds, |c| eprintln!("{}: {} -> {}", c.scene, c.criterion, c.measured))?;
            write_bench(
                &out,
                "physics",
                &serde_json::to_string_pretty(&checks)?,
                &generator::physics::markdown(&checks, seconds),
            )
        }
        Command::Bench {
            which:
                Bench::Generator {
                    config,
                    scenes,
                    frames,
                    frames_large,
                    large_factor,
                    out,
                },
        } => {
            let (paper, _) = generator::DatasetConfig::load(&config)?;
            let opts = generator::bench::BenchOptions {
                scenes,
                frames_small: frames,
                frames_large,
                large_factor: large_factor as usize,
                workers: cores(),
            };
            let result = generator::bench::bench_generator(&paper, &opts, |line| eprintln!("{line}"))?;
            write_bench(
                &out,
                "generator",
                &serde_json::to_string_pretty(&result)?,
                &result.markdown(),
            )
        }
    }
}

fn loss_gap(model: &Path, dataset_dir: &Path, budget: &Path, scenes: usize, stride: usize) -> Result<()> {
    let model = models::LearnedSimulator::load(model, models::Device::Cpu)?;
    let budget = models::TrainConfig::load(budget)?;
    let manifest = dataset::Manifest::read(dataset_dir)?;
    println!("scene,frame,evaluation,plain,jitter,noise,both");
    let mut rows = Vec::new();
    for rel in manifest.train.iter().take(scenes) {
        let scene = models::metrics::EvalScene::of(dataset::Scene::read(&dataset_dir.join(rel))?);
        for g in models::train::loss_gap(&model, &scene, stride, budget.noise_std, budget.seed) {
            println!(
                "{},{},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e}",
                scene.name, g.frame, g.evaluation, g.plain, g.jitter, g.noise, g.both
            );
            rows.push(g);
        }
    }
    let mean = |f: fn(&models::train::LossGap) -> f64| models::metrics::mean(&rows.iter().map(f).collect::<Vec<_>>());
    eprintln!(
        "{} frames: evaluation {:.4e}, plain loss {:.4e}, with jitter {:.4e}, with noise {:.4e}, with both {:.4e}",
        rows.len(),
        mean(|g| g.evaluation),
        mean(|g| g.plain),
        mean(|g| g.jitter),
        mean(|g| g.noise),
        mean(|g| g.both)
    );
    Ok(())
}
