//! `make bench`: the whole study from one bench config, in stages. Datasets and training run
//! as `harness` child processes (each resumable on its own); the measurements run here. Every
//! stage leaves its result as JSON in `results/<name>/stages/`, written then renamed, so a
//! killed bench resumes at the first stage without a result, and `make figures` redraws the
//! report from those files alone.

pub mod config;
mod derive;
mod measure;
pub mod report;

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use dataset::config_file::ConfigFile;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

pub use config::{BenchConfig, DatasetKind};

pub struct StudyOptions {
    pub config: PathBuf,
    /// `results/`: the study writes `results/<name>/`.
    pub results_root: PathBuf,
    /// `data/`: datasets go to `data/<dataset name>/`.
    pub data_root: PathBuf,
    /// The harness executable, for the child stages.
    pub exe: PathBuf,
    pub threads: usize,
    pub jobs: usize,
    pub device: tch::Device,
    /// As given on the command line, for the children.
    pub device_arg: String,
}

/// The bench config a results folder was made with, kept in it.
pub const CONFIG_STAMP: &str = "bench.toml";

pub struct Study {
    pub cfg: BenchConfig,
    pub dir: PathBuf,
    opts: StudyOptions,
    started: Instant,
}

/// A trained model: which dataset, which config, where its run folder is.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainedRun {
    pub dataset_kind: DatasetKind,
    pub dataset_dir: PathBuf,
    pub model: String,
    pub config: PathBuf,
    pub run_dir: PathBuf,
}

impl DatasetKind {
    pub fn label(self) -> &'static str {
        match self {
            DatasetKind::Obstacles => "obstacles",
            DatasetKind::NoObstacles => "no-obstacles",
        }
    }
}

impl Study {
    /// Reads the config, checks every file it names, and claims (or re-opens) its results folder.
    pub fn open(opts: StudyOptions) -> Result<Study> {
        let (cfg, text) = BenchConfig::load_with_text(&opts.config)?;
        let mut inputs: Vec<(&str, &Path)> = vec![("datasets.obstacles", &cfg.datasets.obstacles), ("datasets.no_obstacles", &cfg.datasets.no_obstacles)];
        for m in &cfg.models {
            inputs.push(("models.config", &m.config));
            inputs.push(("models.budget", &m.budget));
        }
        inputs.push(("sweep.budget", &cfg.sweep.budget));
        for t in &cfg.timing.models {
            inputs.push(("timing.models", t));
        }
        for (key, path) in inputs {
            if !path.is_file() {
                bail!("{}: {key} names {}, which does not exist", opts.config.display(), path.display());
            }
        }
        for m in &cfg.models {
            models::ModelConfig::load(&m.config)?;
            models::TrainConfig::load(&m.budget)?;
        }
        let dir = opts.results_root.join(&cfg.name);
        std::fs::create_dir_all(dir.join("stages")).with_context(|| format!("{}: cannot create", dir.display()))?;
        let stamp = dir.join(CONFIG_STAMP);
        match std::fs::read_to_string(&stamp) {
            Ok(old) if old != text => bail!(
                "{}: this results folder was made with another bench config (its copy is {}); \
                 remove the folder or give the config another name",
                dir.display(),
                stamp.display()
            ),
            Ok(_) => {}
            Err(_) => std::fs::write(&stamp, &text).with_context(|| format!("{}", stamp.display()))?,
        }
        Ok(Study { cfg, dir, opts, started: Instant::now() })
    }

    fn log(&self, line: &str) {
        let s = self.started.elapsed().as_secs();
        eprintln!("[bench {:02}:{:02}] {line}", s / 60, s % 60);
    }

    /// Runs `f` unless stage `key` already has a result; stores what it returns.
    fn stage<T: Serialize + DeserializeOwned>(&self, key: &str, f: impl FnOnce() -> Result<T>) -> Result<T> {
        let path = self.dir.join("stages").join(format!("{key}.json"));
        if let Ok(text) = std::fs::read_to_string(&path) {
            if let Ok(v) = serde_json::from_str(&text) {
                self.log(&format!("{key}: done before, kept"));
                return Ok(v);
            }
        }
        self.log(&format!("{key}: starting"));
        let t0 = Instant::now();
        let value = f().with_context(|| format!("bench stage {key}"))?;
        write_atomic(&path, &serde_json::to_string_pretty(&value)?)?;
        let seconds = t0.elapsed().as_secs_f64();
        let times = self.dir.join("stages").join("times.csv");
        let line = format!("{key},{seconds:.1}\n");
        std::fs::OpenOptions::new().create(true).append(true).open(&times).and_then(|mut f| std::io::Write::write_all(&mut f, line.as_bytes())).with_context(|| format!("{}", times.display()))?;
        self.log(&format!("{key}: done in {seconds:.0} s"));
        Ok(value)
    }

    /// Runs `harness <args>` with the terminal, so its progress shows; fails on a non-zero exit.
    fn harness(&self, args: Vec<OsString>) -> Result<()> {
        let shown: Vec<String> = args.iter().map(|a| a.to_string_lossy().into_owned()).collect();
        let status = Command::new(&self.opts.exe)
            .args(&args)
            .env(models::runtime::ALLOCATOR_TUNABLES.0, models::runtime::ALLOCATOR_TUNABLES.1)
            .stdin(std::process::Stdio::null())
            .status()
            .with_context(|| format!("cannot start {}", self.opts.exe.display()))?;
        if !status.success() {
            bail!("`harness {}` failed ({status})", shown.join(" "));
        }
        Ok(())
    }

    fn generate(&self, config: &Path) -> Result<PathBuf> {
        let name = derive::dataset_name(config)?;
        let out = self.opts.data_root.join(&name);
        let jobs = self.opts.jobs.to_string();
        self.harness(vec!["dataset".into(), "--config".into(), config.into(), "--out".into(), out.clone().into(), "--jobs".into(), jobs.into()])?;
        dataset::Manifest::read(&out).with_context(|| format!("{name} was generated, yet"))?;
        Ok(out)
    }

    fn train(&self, model: &Path, budget: &Path, dataset: &Path, out: &Path) -> Result<()> {
        self.harness(vec![
            "train".into(),
            "--config".into(),
            model.into(),
            "--budget".into(),
            budget.into(),
            "--dataset".into(),
            dataset.into(),
            "--out".into(),
            out.into(),
            "--threads".into(),
            self.opts.threads.to_string().into(),
            "--device".into(),
            self.opts.device_arg.clone().into(),
        ])
    }

    fn dataset_dir(&self, kind: DatasetKind) -> Result<PathBuf> {
        let config = match kind {
            DatasetKind::Obstacles => &self.cfg.datasets.obstacles,
            DatasetKind::NoObstacles => &self.cfg.datasets.no_obstacles,
        };
        self.stage(&format!("dataset-{}", kind.label()), || self.generate(config))
    }

    fn train_all(&self) -> Result<Vec<TrainedRun>> {
        let mut runs = Vec::new();
        for &kind in &self.cfg.train_on {
            let data = self.dataset_dir(kind)?;
            for entry in &self.cfg.models {
                let model = models::ModelConfig::load(&entry.config)?.name;
                let run = self.stage(&format!("train-{}-{model}", kind.label()), || {
                    let run_dir = self.dir.join("runs").join(kind.label()).join(&model);
                    self.train(&entry.config, &entry.budget, &data, &run_dir)?;
                    Ok(TrainedRun { dataset_kind: kind, dataset_dir: data.clone(), model: model.clone(), config: entry.config.clone(), run_dir })
                })?;
                runs.push(run);
            }
        }
        Ok(runs)
    }
}

pub(crate) fn write_atomic(path: &Path, text: &str) -> Result<()> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, text).with_context(|| format!("{}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("{}", path.display()))
}

/// The whole study: every stage in order, then the report. Returns the report's path.
pub fn run(opts: StudyOptions) -> Result<PathBuf> {
    let study = Study::open(opts)?;
    study.log(&format!("results in {}", study.dir.display()));
    for kind in [DatasetKind::Obstacles, DatasetKind::NoObstacles] {
        study.dataset_dir(kind)?;
    }
    let runs = study.train_all()?;
    study.accuracy(&runs)?;
    study.timing()?;
    let large = study.solver(&runs)?;
    study.sweep(&runs)?;
    study.scaling(&runs)?;
    study.stability(&runs, large.as_deref())?;
    let report = report::write(&study.dir)?;
    study.log(&format!("report: {}", report.display()));
    Ok(report)
}
