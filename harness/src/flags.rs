//! The command line's flags, and nothing else: each command's flags as a type. Those of the
//! commands hgbench runs as child processes (`dataset`, `dataset-worker`, `train`,
//! `bench-probe`) are defined beside the code that writes them back (`DatasetArgs`, ...), so
//! a flag renamed here cannot leave the study calling the old one.

use std::path::PathBuf;

use clap::builder::RangedU64ValueParser;
use clap::{Parser, Subcommand};
use commands::{Compute, DatasetArgs, PhysicsArgs, PredictabilityArgs, ProbeArgs, ReplayArgs, TrainArgs, WorkerArgs};

/// hgbench: learned 3D multi-material MPM, from dataset to benchmark.
/// Counts, strides and frames of 0 mean nothing: refused when parsed, not taken as 1.
fn at_least_one() -> RangedU64ValueParser<usize> {
    RangedU64ValueParser::new().range(1..)
}

#[derive(Parser)]
#[command(version, about)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand)]
pub enum Command {
    /// Generate a dataset: random obstacle scenes simulated with Taichi MLS-MPM, to HDF5.
    /// Resumable: rerun the same command after an interruption.
    #[command(name = DatasetArgs::SUBCOMMAND)]
    Dataset(DatasetArgs),
    /// (internal) One dataset worker process, driven over stdin/stdout by `dataset`.
    #[command(name = WorkerArgs::SUBCOMMAND, hide = true)]
    DatasetWorker(WorkerArgs),
    /// Export a dataset to another tool's layout (lagrangebench, or gns: geoelements/gns's npz),
    /// or one scene or rollout file as a VTK time series that ParaView opens (vtk).
    Export(ExportArgs),
    /// Print what a scene file holds.
    Inspect { scene: PathBuf },
    /// A dataset at a longer time step: every --every-th frame of each scene of --dataset (the
    /// same trajectories, not new simulations), its normalisation statistics recomputed, for
    /// models that step several frames at a time.
    Stride(StrideArgs),
    /// Compare a trained model's training loss with its evaluation on the same frames: the
    /// one-step error, then the loss without noise or jitter, with HGN's grid jitter, with the
    /// budget's input noise, and with both (CSV on stdout, means on stderr).
    LossGap(LossGapArgs),
    /// Train a learned simulator (HGN, HGN-small, GNS) on a dataset. Resumable: rerun the same
    /// command after an interruption (Ctrl-C saves a checkpoint first).
    #[command(name = TrainArgs::SUBCOMMAND)]
    Train(TrainArgs),
    /// Roll a trained model out on a scene (the paper's Algorithm 1), to a scene file.
    Rollout(RolloutArgs),
    /// Accuracy of a trained model on a split: one-step and rollout MSE, MSE at horizons 1-100,
    /// Sinkhorn divergence, kinetic-energy error, and whether each rollout survived.
    Evaluate(EvaluateArgs),
    /// The predictability floor of a split: each scene simulated again by the MPM from initial
    /// positions displaced by each --displacements value, scored as a model's rollout beside the
    /// ballistic baseline, by material. Resumable: saved after each twin; rerun to go on.
    #[command(name = PredictabilityArgs::SUBCOMMAND)]
    Predictability(PredictabilityArgs),
    /// (internal) Time one model on one dataset, for `bench models`.
    #[command(name = ProbeArgs::SUBCOMMAND, hide = true)]
    BenchProbe(ProbeArgs),
    /// The MPM replaying stored scenes, timed in a process of its own (run by the study).
    #[command(name = ReplayArgs::SUBCOMMAND, hide = true)]
    MpmReplay(ReplayArgs),
    /// Benchmarks.
    Bench {
        #[command(subcommand)]
        which: Bench,
    },
}

#[derive(clap::Args)]
pub struct ExportArgs {
    /// Dataset folder (with manifest.json), for lagrangebench and gns
    #[arg(long, required_if_eq_any([("format", "lagrangebench"), ("format", "gns")]))]
    pub dataset: Option<PathBuf>,
    /// Scene or rollout file, for vtk
    #[arg(long, required_if_eq("format", "vtk"))]
    pub scene: Option<PathBuf>,
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, value_enum, default_value = "lagrangebench")]
    pub format: ExportFormat,
    /// lagrangebench, gns: the connectivity radius its neighbour list is built for (the
    /// lagrangebench export states the memory LagrangeBench's list will take at it)
    #[arg(long, default_value_t = 0.015)]
    pub radius: f64,
    /// vtk: every N-th frame
    #[arg(long, default_value_t = 1, value_parser = at_least_one())]
    pub every: usize,
}

#[derive(clap::Args)]
pub struct StrideArgs {
    /// Dataset folder (with manifest.json)
    #[arg(long)]
    pub dataset: PathBuf,
    /// Frames a step: keep frames 0, N, 2N, ...
    #[arg(long, value_parser = at_least_one())]
    pub every: usize,
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(clap::Args)]
pub struct LossGapArgs {
    /// Checkpoint folder (a run's best/ or last/)
    #[arg(long)]
    pub model: PathBuf,
    /// Dataset folder (with manifest.json)
    #[arg(long, default_value = "data/quick")]
    pub dataset: PathBuf,
    /// Training budget whose noise to apply
    #[arg(long, default_value = "configs/train/bench-quick.toml")]
    pub budget: PathBuf,
    /// The first N training scenes
    #[arg(long, default_value_t = 2, value_parser = at_least_one())]
    pub scenes: usize,
    /// Every N-th frame
    #[arg(long, default_value_t = 10, value_parser = at_least_one())]
    pub stride: usize,
}

#[derive(clap::Args)]
pub struct RolloutArgs {
    /// Checkpoint folder (e.g. results/runs/quick/hgn/best) or stem of model.{json,safetensors}
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// Ground-truth scene: its first m + 1 frames start the rollout
    #[arg(long)]
    pub scene: PathBuf,
    #[arg(long)]
    pub out: PathBuf,
    /// Frames in all [default: the scene's]
    #[arg(long, value_parser = at_least_one())]
    pub frames: Option<usize>,
    #[command(flatten)]
    pub compute: Compute,
}

#[derive(clap::Args)]
pub struct EvaluateArgs {
    /// Checkpoint folder (e.g. results/runs/quick/hgn/best) or stem of model.{json,safetensors}
    #[arg(long)]
    pub checkpoint: PathBuf,
    #[arg(long, default_value = "data/quick")]
    pub dataset: PathBuf,
    #[arg(long, value_enum, default_value = "valid")]
    pub split: SplitArg,
    /// At most this many scenes
    #[arg(long, default_value_t = 5, value_parser = at_least_one())]
    pub scenes: usize,
    /// One-step MSE over every N-th frame
    #[arg(long, default_value_t = 1, value_parser = at_least_one())]
    pub frame_stride: usize,
    /// The frame each rollout's given frames start at
    #[arg(long, default_value_t = 0)]
    pub rollout_start: usize,
    /// Frames of each rollout, the given ones included [default: to the scene's end]
    #[arg(long)]
    pub rollout_frames: Option<usize>,
    /// Where the JSON and markdown go [default: beside the checkpoint]
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub compute: Compute,
}

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum SplitArg {
    Train,
    Valid,
    Test,
}

impl SplitArg {
    pub fn split(self) -> dataset::Split {
        match self {
            SplitArg::Train => dataset::Split::Train,
            SplitArg::Valid => dataset::Split::Valid,
            SplitArg::Test => dataset::Split::Test,
        }
    }
}

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum ExportFormat {
    Lagrangebench,
    /// geoelements/gns's npz layout
    Gns,
    Vtk,
}

#[derive(Subcommand)]
pub enum Bench {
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
    /// Training runs side by side: their validation curves (one-step and rollout, against
    /// training seconds and steps, with the better baseline) and a table of what each changed
    /// against the first, from their log.csv; the runs must share a dataset and evaluation frames.
    Curves {
        /// A run folder, as LABEL=DIR or DIR (labelled by its name); once a run, the first is
        /// the one the others are compared with
        #[arg(long = "run", required = true)]
        runs: Vec<study::compare::LabelledRun>,
        /// Where CURVES.md, figures/ and tables/ go
        #[arg(long)]
        out: PathBuf,
        /// The figures' title
        #[arg(long, default_value = "training options")]
        title: String,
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
        #[arg(long, default_value_t = 2, value_parser = at_least_one())]
        scenes: usize,
        #[arg(long, default_value_t = 150, value_parser = at_least_one())]
        frames: usize,
        #[arg(long, default_value_t = 60, value_parser = at_least_one())]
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
    Physics(PhysicsArgs),
    /// Taichi Elements (the paper's data source) beside this solver on the same scenes: the dam
    /// break against experiment, a sand column's collapse, a snow drop, at 64 cells.
    TaichiElements {
        /// A checkout of taichi-dev/taichi_elements (holds engine/mpm_solver.py)
        #[arg(long)]
        te_dir: PathBuf,
        /// The Python with Taichi 1.7.4 that runs it
        #[arg(long, default_value = ".venv/bin/python")]
        python: PathBuf,
        #[arg(long, default_value = "scripts/taichi_elements_run.py")]
        script: PathBuf,
        /// Where taichi-elements.{json,md} and the runs' files go
        #[arg(long, default_value = "results/taichi-elements")]
        out: PathBuf,
    },
    /// HGN, HGN-small and GNS (and the ghost-particle GNS on obstacle scenes): inference and
    /// training ms per frame, peak memory, achieved GFLOP/s against the machine's matmul.
    Models(ModelsArgs),
}

#[derive(clap::Args)]
pub struct ModelsArgs {
    /// Dataset without obstacles (HGN, HGN-small, GNS)
    #[arg(long, default_value = "data/quick-no-obstacles")]
    pub no_obstacles: PathBuf,
    /// Dataset with obstacles (adds GNS with ghost particles)
    #[arg(long, default_value = "data/quick")]
    pub obstacles: PathBuf,
    /// Folder of the model configs
    #[arg(long, default_value = "configs/model")]
    pub models: PathBuf,
    /// Validation (inference) and training scenes per dataset
    #[arg(long, default_value_t = 5, value_parser = at_least_one())]
    pub scenes: usize,
    /// Time every N-th frame (from frame m)
    #[arg(long, default_value_t = 25, value_parser = at_least_one())]
    pub stride: usize,
    /// Stop timing a phase (inference, training) of a model after this long, once it has 3 frames
    #[arg(long, default_value_t = 120.0)]
    pub seconds_per_phase: f64,
    #[arg(long, default_value = "results/bench")]
    pub out: PathBuf,
    #[command(flatten)]
    pub compute: Compute,
}

#[cfg(test)]
mod tests {
    use std::ffi::OsString;

    use super::*;
    use commands::Shard;

    fn parse(args: Vec<OsString>) -> Command {
        let mut argv: Vec<OsString> = vec!["harness".into()];
        argv.extend(args);
        Cli::try_parse_from(argv).unwrap_or_else(|e| panic!("{e}")).command
    }

    #[test]
    fn the_child_commands_the_study_writes_parse_back_to_the_same_flags() {
        let compute = Compute {
            device: "cuda:1".into(),
            threads: Some(3),
        };
        let dataset = DatasetArgs {
            config: "a b/c.toml".into(),
            out: Some("data/x".into()),
            jobs: Some(2),
            shard: Some(Shard { index: 1, count: 4 }),
            max_memory_gib: Some(3.5),
        };
        assert!(matches!(parse(dataset.to_args()), Command::Dataset(a) if a == dataset));
        let bare = DatasetArgs {
            out: None,
            jobs: None,
            shard: None,
            max_memory_gib: None,
            ..dataset
        };
        assert!(matches!(parse(bare.to_args()), Command::Dataset(a) if a == bare));
        let worker = WorkerArgs {
            config: "c.toml".into(),
            out: "o".into(),
        };
        assert!(matches!(parse(worker.to_args()), Command::DatasetWorker(a) if a == worker));
        let train = TrainArgs {
            config: "m.toml".into(),
            budget: "b.toml".into(),
            dataset: "d".into(),
            out: Some("r".into()),
            compute: compute.clone(),
            stop_after: Some(7),
        };
        assert!(matches!(parse(train.to_args()), Command::Train(a) if a == train));
        let probe = ProbeArgs {
            model: "m.toml".into(),
            dataset: "d".into(),
            scenes: 5,
            stride: 25,
            seconds_per_phase: 0.25,
            out: "p.json".into(),
            compute,
        };
        assert!(matches!(parse(probe.to_args()), Command::BenchProbe(a) if a == probe));
        let physics = PhysicsArgs {
            seconds: 1.5,
            out: "r s/physics".into(),
        };
        assert!(matches!(
            parse(physics.to_args()),
            Command::Bench { which: Bench::Physics(a) } if a == physics
        ));
        let twins = PredictabilityArgs {
            dataset: "data/m n".into(),
            split: dataset::Split::Test,
            scenes: 3,
            displacements: vec![0.0, 2.5e-5, 1e-3],
            seed: 9,
            given: 4,
            out: "r/p".into(),
        };
        assert!(matches!(parse(twins.to_args()), Command::Predictability(a) if a == twins));
        let replay = ReplayArgs {
            scenes: vec!["d/valid/00000.h5".into(), "d e/valid/00001.h5".into()],
            frames: Some(20),
            out: "r/t.json".into(),
        };
        assert!(matches!(parse(replay.to_args()), Command::MpmReplay(a) if a == replay));
        let whole = ReplayArgs { frames: None, ..replay };
        assert!(matches!(parse(whole.to_args()), Command::MpmReplay(a) if a == whole));
    }

    #[test]
    fn a_displacement_beyond_a_cell_or_below_zero_is_refused_with_its_value() {
        let parse_twins = |d: &str| match parse(vec!["predictability".into(), "--displacements".into(), d.into()]) {
            Command::Predictability(a) => a,
            _ => unreachable!("the predictability command"),
        };
        assert!(parse_twins("0,1e-4").check(1.0 / 64.0).is_ok());
        for bad in ["0,-1e-4", "0.02", "nan"] {
            let err = parse_twins(bad).check(1.0 / 64.0).unwrap_err().to_string();
            assert!(err.contains("--displacements") && err.contains("dx"), "{bad}: {err}");
        }
    }
}
