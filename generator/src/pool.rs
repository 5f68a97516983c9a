//! `harness dataset`: generates a dataset with worker processes (one per core by default),
//! resumable and shardable. A scene file appears only once complete (write, then rename), so a
//! killed run loses at most the scenes in flight; rerunning the same command finishes the rest.
//! The manifest, with the normalisation statistics, is written once every scene exists.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use dataset::manifest::{MANIFEST_FILE, compute_stats};
use dataset::{Manifest, SCHEMA_VERSION, Scene, Split};
use indicatif::{ProgressBar, ProgressStyle};

use crate::worker::Report;
use commands::{DatasetArgs, WorkerArgs, cores};
use dataset::config::{DatasetConfig, SceneId};

/// The config a dataset folder was made with, kept beside its scenes.
pub const CONFIG_STAMP: &str = "dataset.toml";

#[derive(Debug, Clone, Default)]
pub struct Summary {
    pub out_dir: PathBuf,
    pub generated: usize,
    pub already_done: usize,
    /// Scenes of the whole dataset (all shards) still missing.
    pub missing: usize,
    pub manifest_written: bool,
    pub cpu_seconds: f64,
    /// Frames reported (the initial state of each scene included), for the progress rate.
    pub frames: usize,
    /// Frames simulated (the initial state excluded), for CPU seconds per frame.
    pub simulated_frames: usize,
    pub wall_seconds: f64,
}

/// Generates the dataset `args` asks for; `exe` is the binary whose `dataset-worker` runs a worker.
pub fn generate_dataset(args: &DatasetArgs, exe: &Path) -> Result<Summary> {
    let (config, text) = DatasetConfig::load(&args.config)?;
    check_memory(args, &config)?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("data").join(&config.name));
    std::fs::create_dir_all(&out).with_context(|| format!("{}: cannot create", out.display()))?;
    // One run per dataset folder: a second would generate the same scenes beside the first.
    let _lock = dataset::lock::FolderLock::acquire(&out)?;
    check_stamp(&out, &args.config, &text)?;

    let ids = config.scene_ids();
    let mine: Vec<SceneId> = ids
        .iter()
        .enumerate()
        .filter(|(i, _)| args.shard.is_none_or(|s| *i as u32 % s.count == s.index))
        .map(|(_, id)| *id)
        .collect();
    let todo: Vec<SceneId> = mine
        .iter()
        .copied()
        .filter(|id| !is_complete(&out, *id, &text))
        .collect();
    let mut summary = Summary {
        out_dir: out.clone(),
        already_done: mine.len() - todo.len(),
        ..Default::default()
    };
    let start = Instant::now();
    if !todo.is_empty() {
        run_workers(args, exe, &config, &out, &todo, &mut summary)?;
    }
    summary.wall_seconds = start.elapsed().as_secs_f64();
    summary.missing = ids.iter().filter(|id| !is_complete(&out, **id, &text)).count();
    if summary.missing == 0 {
        write_manifest(&config, &text, &out)?;
        summary.manifest_written = true;
    }
    Ok(summary)
}

/// Refuses, before any folder or worker exists, a config whose largest scene would not fit
/// the memory the workers may use (`Footprint`).
fn check_memory(args: &DatasetArgs, config: &DatasetConfig) -> Result<()> {
    let scenes = (config.total_scenes() / args.shard.map_or(1, |s| s.count)) as usize;
    let jobs = args.jobs.unwrap_or_else(cores).clamp(1, scenes.max(1));
    let limit = args
        .max_memory_gib
        .unwrap_or_else(dataset::resources::default_limit_gib);
    crate::footprint::Footprint::of(config)
        .check(config, jobs, limit)
        .map_err(|message| anyhow::anyhow!("{}: {message}", args.config.display()))
}

/// A folder belongs to one config: refuse to mix scenes of two.
fn check_stamp(out: &Path, config_path: &Path, text: &str) -> Result<()> {
    let stamp = out.join(CONFIG_STAMP);
    match std::fs::read_to_string(&stamp) {
        Ok(existing) if existing == text => Ok(()),
        // A start that made no scene (a config whose groups could not be placed, say) holds
        // nothing: its stamp does not refuse the corrected config.
        Ok(_) if !holds_scenes(out) => {
            std::fs::write(&stamp, text).with_context(|| format!("{}: cannot write", stamp.display()))
        }
        Ok(_) => bail!(
            "{} holds a dataset made with another config than {} (see {}); choose another --out or remove the folder",
            out.display(),
            config_path.display(),
            stamp.display()
        ),
        Err(_) => std::fs::write(&stamp, text).with_context(|| format!("{}: cannot write", stamp.display())),
    }
}

/// Whether any split folder holds a scene file.
fn holds_scenes(out: &Path) -> bool {
    Split::ALL.iter().any(|split| {
        std::fs::read_dir(out.join(split.name()))
            .is_ok_and(|mut d| d.any(|e| e.is_ok_and(|e| e.path().extension().is_some_and(|x| x == "h5"))))
    })
}

/// A scene is done when its file exists and its header reads back with this config and this
/// solver: a default changed in the code leaves the config's text as it was.
fn is_complete(out: &Path, id: SceneId, text: &str) -> bool {
    Scene::read_header(&out.join(id.relative_path()))
        .is_ok_and(|h| h.config == text && h.generator_version == crate::generate::GENERATOR_VERSION)
}

struct Worker {
    child: Child,
    stdin: Option<ChildStdin>,
    scene: Option<SceneId>,
    log: PathBuf,
}

impl Worker {
    fn send(&mut self, id: SceneId) -> Result<()> {
        let stdin = self.stdin.as_mut().expect("worker stdin open while dispatching");
        writeln!(stdin, "{id}")
            .and_then(|_| stdin.flush())
            .context("a worker closed its input")?;
        self.scene = Some(id);
        Ok(())
    }
}

enum Event {
    Report(usize, Report),
    Exited(usize),
}

fn run_workers(
    args: &DatasetArgs,
    exe: &Path,
    config: &DatasetConfig,
    out: &Path,
    todo: &[SceneId],
    summary: &mut Summary,
) -> Result<()> {
    let jobs = args.jobs.unwrap_or_else(cores).max(1).min(todo.len());
    let logs = out.join("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("{}: cannot create", logs.display()))?;
    let (tx, rx) = mpsc::channel();
    let workers: Result<Vec<Worker>> = (0..jobs)
        .map(|k| spawn_worker(k, exe, args, out, &logs, tx.clone()))
        .collect();
    drop(tx);
    let mut d = Dispatch {
        workers: workers?,
        queue: todo.iter().copied().collect(),
        scenes: todo.len(),
        failure: None,
        bar: progress_bar((todo.len() * config.frames) as u64),
        interactive: std::io::stderr().is_terminal(),
        started: Instant::now(),
        summary,
    };
    for k in 0..d.workers.len() {
        if let Some(id) = d.queue.pop_front() {
            d.workers[k].send(id)?;
        }
    }
    let mut live = d.workers.len();
    while live > 0 {
        let Ok(event) = rx.recv() else { break };
        match event {
            Event::Report(_, Report::Frame { .. }) => d.frame(),
            Event::Report(
                k,
                Report::Done {
                    id,
                    frames,
                    cpu_seconds,
                },
            ) => d.done(k, id, frames, cpu_seconds)?,
            Event::Report(k, Report::Failed { id, message }) => d.failed(k, id, message, &args.config),
            Event::Exited(k) => {
                live -= 1;
                d.exited(k);
            }
        }
    }
    d.finish()
}

/// The workers, the scenes not yet handed out, and the first failure: after one, no new scene
/// is handed out and idle workers are told to exit, while busy ones finish theirs.
struct Dispatch<'a> {
    workers: Vec<Worker>,
    queue: VecDeque<SceneId>,
    scenes: usize,
    failure: Option<String>,
    bar: ProgressBar,
    interactive: bool,
    started: Instant,
    summary: &'a mut Summary,
}

impl Dispatch<'_> {
    fn frame(&mut self) {
        self.bar.inc(1);
        self.summary.frames += 1;
        let fps = self.summary.frames as f64 / self.started.elapsed().as_secs_f64().max(1e-9);
        self.bar.set_message(format!(
            "{}/{} scenes, {fps:.1} frames/s",
            self.summary.generated, self.scenes
        ));
    }

    fn done(&mut self, k: usize, id: SceneId, frames: usize, cpu_seconds: f64) -> Result<()> {
        let summary = &mut *self.summary;
        summary.generated += 1;
        summary.cpu_seconds += cpu_seconds;
        let simulated = frames.saturating_sub(1);
        summary.simulated_frames += simulated;
        let line = format!(
            "scene {id}: {frames} frames, {:.3} CPU-s per frame",
            cpu_seconds / simulated.max(1) as f64
        );
        if self.interactive {
            self.bar.println(line);
        } else {
            eprintln!("[{}/{}] {line}", summary.generated, self.scenes);
        }
        let w = &mut self.workers[k];
        w.scene = None;
        match self.queue.pop_front() {
            Some(next) if self.failure.is_none() => w.send(next)?,
            _ => w.stdin = None, // EOF: the worker exits
        }
        Ok(())
    }

    fn failed(&mut self, k: usize, id: SceneId, message: String, config: &Path) {
        // The generator's errors name their scene already.
        let scene = format!("scene {id}: ");
        let message = if message.starts_with(&scene) {
            message
        } else {
            scene + &message
        };
        self.failure.get_or_insert(format!("{}: {message}", config.display()));
        self.queue.clear();
        for w in self.workers.iter_mut().filter(|w| w.scene.is_none()) {
            w.stdin = None;
        }
        self.workers[k].scene = None;
        self.workers[k].stdin = None;
    }

    fn exited(&mut self, k: usize) {
        let w = &mut self.workers[k];
        if let Some(id) = w.scene.take() {
            self.failure.get_or_insert(format!(
                "worker {k} died while generating scene {id}; its log: {}",
                w.log.display()
            ));
            self.queue.clear();
        }
        w.stdin = None;
    }

    fn finish(mut self) -> Result<()> {
        for w in self.workers.iter_mut() {
            let _ = w.child.wait();
        }
        self.bar.finish_and_clear();
        match self.failure {
            Some(f) => bail!(
                "{f}\n({} scenes finished and kept; rerun the same command to resume)",
                self.summary.generated
            ),
            None => Ok(()),
        }
    }
}

/// Starts worker `k` (its stderr to `logs/worker-<k>.log`) and a thread that forwards its
/// reports to `tx`.
fn spawn_worker(
    k: usize,
    exe: &Path,
    args: &DatasetArgs,
    out: &Path,
    logs: &Path,
    tx: mpsc::Sender<Event>,
) -> Result<Worker> {
    let log = logs.join(format!("worker-{k}.log"));
    let log_file = std::fs::File::create(&log).with_context(|| format!("{}: cannot create", log.display()))?;
    let worker = WorkerArgs {
        config: args.config.clone(),
        out: out.to_path_buf(),
    };
    let mut child = Command::new(exe)
        .args(worker.to_args())
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(log_file)
        .spawn()
        .with_context(|| format!("cannot start worker {}", exe.display()))?;
    let stdout = child.stdout.take().expect("piped stdout");
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if let Some(r) = Report::parse(&line) {
                let _ = tx.send(Event::Report(k, r));
            }
        }
        let _ = tx.send(Event::Exited(k));
    });
    let stdin = child.stdin.take();
    Ok(Worker {
        child,
        stdin,
        scene: None,
        log,
    })
}

fn progress_bar(len: u64) -> ProgressBar {
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template("{spinner} [{elapsed_precise}] {wide_bar} {pos}/{len} frames  {msg}  ETA {eta}")
            .expect("valid template"),
    );
    bar
}

fn write_manifest(config: &DatasetConfig, text: &str, out: &Path) -> Result<()> {
    let rel = |split: Split| -> Vec<PathBuf> { (0..config.splits.count(split)).map(|i| split.scene_path(i)).collect() };
    let (train, valid, test) = (rel(Split::Train), rel(Split::Valid), rel(Split::Test));
    let existing = Manifest::read(out).ok();
    if existing.as_ref().is_some_and(|m| m.config == text) {
        return Ok(());
    }
    let manifest = manifest_of(config, text, out, train, valid, test)?;
    manifest
        .write(out)
        .with_context(|| format!("{}: cannot write {MANIFEST_FILE}", out.display()))
}

/// The manifest of the scenes in `out`, split as given, with its normalisation statistics:
/// from the training split, or from all scenes where it has none.
pub fn manifest_of(
    config: &DatasetConfig,
    text: &str,
    out: &Path,
    train: Vec<PathBuf>,
    valid: Vec<PathBuf>,
    test: Vec<PathBuf>,
) -> Result<Manifest> {
    let stat_scenes = dataset::manifest::stats_scenes(&train, &valid, &test);
    let stats =
        compute_stats(out, &stat_scenes).with_context(|| format!("{}: normalisation statistics", out.display()))?;
    Ok(Manifest {
        schema_version: SCHEMA_VERSION,
        name: config.name.clone(),
        with_obstacles: config.scene.obstacles > 0,
        dx: config.solver.dx(),
        frame_dt: config.solver.frame_dt,
        frames: config.frames,
        frame_stride: 1,
        train,
        valid,
        test,
        stats,
        config: text.to_string(),
    })
}
