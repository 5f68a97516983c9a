//! The `harness` command line: parses (`flags`) and dispatches, one short function a command;
//! the work lives in the crates.

mod flags;

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Parser;
use commands::{Compute, DatasetArgs, TrainArgs, cores};
use dataset::config_file::ConfigFile;
use flags::{Bench, Cli, Command, EvaluateArgs, ExportArgs, ExportFormat, ModelsArgs, RolloutArgs, StrideArgs};

/// The exit status of a command stopped by Ctrl-C (128 + SIGINT), so `train && evaluate` stops.
const INTERRUPTED: i32 = 130;

fn main() {
    models::runtime::with_allocator_tunables();
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_env("HGBENCH_LOG").unwrap_or_else(|_| "warn".into()))
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    // The last line of defence behind each door's estimate; held until the command returns.
    let _watchdog = dataset::resources::Watchdog::default_ceiling().and_then(|ceiling| {
        let command: Vec<String> = std::env::args().skip(1).take(3).collect();
        dataset::resources::Watchdog::start(ceiling, format!("harness {}", command.join(" ")))
    });
    match run(cli.command) {
        Ok(Done::Finished) => {}
        Ok(Done::Interrupted) => std::process::exit(INTERRUPTED),
        Err(e) => {
            eprintln!("error: {}", message(&e));
            std::process::exit(1);
        }
    }
}

/// The error and its causes, each once: our errors often print their source already (a
/// path's "No such file or directory"), and anyhow's `{:#}` would repeat it.
fn message(e: &anyhow::Error) -> String {
    let mut text = e.to_string();
    for cause in e.chain().skip(1) {
        let cause = cause.to_string();
        if !text.contains(&cause) {
            text += ": ";
            text += &cause;
        }
    }
    text
}

/// How a command that did not fail ended.
enum Done {
    Finished,
    Interrupted,
}

fn run(command: Command) -> Result<Done> {
    match command {
        Command::Dataset(args) => dataset(&args)?,
        Command::DatasetWorker(args) => generator::worker::run_worker(&args.config, &args.out)?,
        Command::Export(args) => export(&args)?,
        Command::Inspect { scene } => print!("{}: {}", scene.display(), dataset::Scene::read(&scene)?.summary()),
        Command::Stride(args) => stride(&args)?,
        Command::LossGap(a) => eval::loss_gap::print(&a.model, &a.budget, &a.dataset, a.scenes, a.stride)?,
        Command::Train(args) => return train(&args),
        Command::Rollout(args) => rollout(&args)?,
        Command::Evaluate(args) => evaluate(&args)?,
        Command::Predictability(args) => twins::predictability(&args)?,
        Command::BenchProbe(args) => eval::probe::run_probe(&args)?,
        Command::MpmReplay(args) => generator::twin::replay_to_file(&args)?,
        Command::Bench { which } => bench(which)?,
    }
    Ok(Done::Finished)
}

fn exe() -> Result<PathBuf> {
    std::env::current_exe().context("cannot find the harness executable")
}

fn setup(compute: &Compute) -> Result<models::Device> {
    Ok(models::runtime::setup(compute)?)
}

fn dataset(args: &DatasetArgs) -> Result<()> {
    let s = generator::pool::generate_dataset(args, &exe()?)?;
    eprintln!(
        "{}: {} scenes generated, {} already there; {:.1} s wall, {:.3} CPU-s per frame",
        s.out_dir.display(),
        s.generated,
        s.already_done,
        s.wall_seconds,
        s.cpu_seconds / s.simulated_frames.max(1) as f64
    );
    if s.manifest_written {
        let manifest = s.out_dir.join(dataset::manifest::MANIFEST_FILE);
        eprintln!("dataset complete: {}", manifest.display());
    } else {
        eprintln!(
            "{} scenes of the dataset still missing (other shards?); rerun to finish",
            s.missing
        );
    }
    Ok(())
}

fn stride(args: &StrideArgs) -> Result<()> {
    let s = dataset::stride::stride_dataset(&args.dataset, args.every, &args.out)?;
    eprintln!(
        "{}: {} scenes of {} frames, {:.4} s a frame",
        args.out.display(),
        s.scenes,
        s.frames,
        s.frame_dt
    );
    Ok(())
}

fn export(args: &ExportArgs) -> Result<()> {
    match args.format {
        ExportFormat::Lagrangebench => {
            let dataset = args
                .dataset
                .as_ref()
                .context("--dataset is required for lagrangebench")?;
            let opts = dataset::export::LagrangeBenchOptions { radius: args.radius };
            let s = dataset::export::export_lagrangebench(dataset, &args.out, &opts)?;
            eprintln!(
                "{} trajectories of {} particles ({} of them fixed obstacle particles at spacing {})",
                s.trajectories, s.particles, s.obstacle_particles, s.particle_spacing
            );
            let n = &s.neighbour_list;
            let gib = |b: u64| b as f64 / f64::from(1u32 << 30);
            eprintln!(
                "LagrangeBench's neighbour list at radius {}: {:.1} neighbours a particle, {:?} cells, \
                 densest cell {} (first frames) and {} (any frame): {:.2} + {:.2} GiB",
                n.radius,
                n.mean_neighbours,
                n.cells,
                n.first_frame_occupancy,
                n.worst_occupancy,
                gib(n.first_frame_bytes),
                gib(n.worst_bytes)
            );
        }
        ExportFormat::Gns => {
            let dataset = args.dataset.as_ref().context("--dataset is required for gns")?;
            let n = generator::export_gns::export_gns(dataset, &args.out, args.radius)?;
            eprintln!("{n} trajectories");
        }
        ExportFormat::Vtk => {
            let path = args.scene.as_ref().context("--scene is required for vtk")?;
            let name = path
                .file_stem()
                .map_or("scene".into(), |s| s.to_string_lossy().to_string());
            let files = dataset::vtk::export_vtk(&dataset::Scene::read(path)?, &name, &args.out, args.every)?;
            eprintln!("{} files", files.len());
        }
    }
    eprintln!("wrote {}", args.out.display());
    Ok(())
}

fn train(args: &TrainArgs) -> Result<Done> {
    let device = setup(&args.compute)?;
    let model = models::ModelConfig::load(&args.config)?;
    let budget = train::TrainConfig::load(&args.budget)?;
    let out = args.run_dir(&dataset::Manifest::read(&args.dataset)?.name, &model.name);
    let opts = train::TrainOptions {
        device,
        progress: true,
        stop_after: args.stop_after,
        check_memory: true,
    };
    let outcome = train::train(model, budget, &args.dataset, &out, &opts)?;
    eprintln!("{}", outcome.summary(&out));
    Ok(if outcome.interrupted {
        Done::Interrupted
    } else {
        Done::Finished
    })
}

fn rollout(args: &RolloutArgs) -> Result<()> {
    let model = models::LearnedSimulator::load(&args.checkpoint, setup(&args.compute)?)?;
    let (frames, ms) = eval::rollout_file::rollout_to_file(&model, &args.scene, &args.out, args.frames)?;
    eprintln!("{}: {frames} frames, {ms:.1} ms per frame", args.out.display());
    Ok(())
}

fn evaluate(args: &EvaluateArgs) -> Result<()> {
    let opts = eval::accuracy::AccuracyOptions {
        split: args.split.split(),
        scenes: args.scenes,
        frame_stride: args.frame_stride,
        rollout_start: args.rollout_start,
        rollout_frames: args.rollout_frames,
        ..Default::default()
    };
    let device = setup(&args.compute)?;
    let md = eval::accuracy::evaluate_to_files(&args.checkpoint, device, &args.dataset, &opts, args.out.as_deref())?;
    println!("{md}");
    Ok(())
}

fn bench(which: Bench) -> Result<()> {
    match which {
        Bench::Run {
            config,
            results,
            data,
            jobs,
            compute,
        } => {
            let opts = study::StudyOptions {
                config,
                results_root: results,
                data_root: data,
                exe: exe()?,
                threads: compute.threads(),
                jobs: jobs.unwrap_or_else(cores),
                device: setup(&compute)?,
                device_arg: compute.device.clone(),
            };
            println!("{}", study::run(opts)?.display());
        }
        Bench::Figures { results } => {
            anyhow::ensure!(
                results.join("stages").is_dir(),
                "{}: no stage results here (run `make bench` first)",
                results.display()
            );
            println!("{}", study::report::write(&results)?.display());
        }
        Bench::Curves { runs, out, title } => println!("{}", study::compare::write(&runs, &out, &title)?.display()),
        Bench::Physics(args) => bench_physics(args.seconds, &args.out)?,
        Bench::TaichiElements {
            te_dir,
            python,
            script,
            out,
        } => bench_taichi_elements(&te_dir, &python, &script, &out)?,
        Bench::Generator {
            config,
            scenes,
            frames,
            frames_large,
            large_factor,
            out,
        } => {
            let (paper, _) = dataset::config::DatasetConfig::load(&config)?;
            let opts = generator::bench::BenchOptions {
                scenes,
                frames_small: frames,
                frames_large,
                large_factor: large_factor as usize,
                workers: cores(),
            };
            let result = generator::bench::bench_generator(&paper, &opts, |line| eprintln!("{line}"))?;
            generator::driver::shutdown()?;
            write_bench(
                &out,
                "generator",
                &serde_json::to_string_pretty(&result)?,
                &result.markdown(),
            )?;
        }
        Bench::Models(args) => bench_models(&args)?,
    }
    Ok(())
}

fn bench_models(args: &ModelsArgs) -> Result<()> {
    let device = setup(&args.compute)?;
    for data in [&args.no_obstacles, &args.obstacles] {
        dataset::Manifest::read(data)?; // a missing dataset fails here, before any timing
    }
    let configs: Vec<PathBuf> = eval::bench_models::MODELS
        .iter()
        .map(|n| args.models.join(format!("{n}.toml")))
        .collect();
    let gflops = eval::matmul::matmul_gflops(2048, 5, device);
    eprintln!(
        "matmul 2048^3 on {} threads: {gflops:.0} GFLOP/s",
        args.compute.threads()
    );
    let opts = eval::bench_models::BenchOptions {
        cases: eval::bench_models::cases(&args.no_obstacles, &args.obstacles, &configs)?,
        scenes: args.scenes,
        stride: args.stride,
        seconds_per_phase: args.seconds_per_phase,
        threads: args.compute.threads(),
        device: args.compute.device.clone(),
        exe: exe()?,
        out_dir: args.out.join("probes"),
    };
    let bench = eval::bench_models::run(&opts, gflops, |l| eprintln!("{l}"));
    eval::bench_models::write(&bench, &args.out)?;
    println!("{}", bench.markdown());
    Ok(())
}

fn bench_physics(seconds: f32, out: &Path) -> Result<()> {
    anyhow::ensure!(
        seconds.is_finite() && (0.1..=60.0).contains(&seconds),
        "--seconds must be in [0.1, 60], got {seconds}"
    );
    let checks =
        generator::physics_checks::checks(seconds, |c| eprintln!("{}: {} -> {}", c.scene, c.criterion, c.measured))?;
    generator::driver::shutdown()?;
    let md = generator::physics_checks::markdown(&checks, seconds);
    write_bench(out, "physics", &serde_json::to_string_pretty(&checks)?, &md)
}

fn bench_taichi_elements(dir: &Path, python: &Path, script: &Path, out: &Path) -> Result<()> {
    let engine = dir.join("engine/mpm_solver.py");
    anyhow::ensure!(
        engine.is_file(),
        "--te-dir {}: no engine/mpm_solver.py; a checkout of taichi-dev/taichi_elements is expected",
        dir.display()
    );
    anyhow::ensure!(script.is_file(), "--script {}: not found", script.display());
    let te = generator::taichi_elements::TaichiElements {
        dir: dir.into(),
        python: python.into(),
        script: script.into(),
        work: out.join("runs"),
    };
    let c = generator::taichi_elements::compare(&te, |scene| eprintln!("{scene}: both solvers"))?;
    generator::driver::shutdown()?;
    let md = format!(
        "This solver and Taichi Elements ({}) on the same particles, grid (64 cells) and frames \
         (`harness bench taichi-elements`).\n\n{}",
        dir.display(),
        generator::taichi_elements::table(&c).markdown()
    );
    write_bench(out, "taichi-elements", &serde_json::to_string_pretty(&c)?, &md)
}

/// A benchmark's result as `<out>/<stem>.json` and `<out>/<stem>.md`; the markdown also to stdout.
fn write_bench(out: &Path, stem: &str, json_text: &str, md: &str) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("{}: cannot create", out.display()))?;
    dataset::atomic::write(&out.join(format!("{stem}.json")), json_text)?;
    dataset::atomic::write(&out.join(format!("{stem}.md")), md)?;
    println!("{md}");
    Ok(())
}
