//! `make bench`: the whole study from one bench config, in stages. Datasets and training run
//! as `harness` child processes (each resumable on its own); the measurements run here. Every
//! stage leaves its result as JSON in `results/<name>/stages/`, written then renamed, so a
//! killed bench resumes at the first stage without a result, and `make figures` redraws the
//! report from those files alone.

mod against_solver;
mod budgets;
pub mod compare;
pub mod config;
mod curves;
mod derive;
pub mod figures;
mod measure;
pub mod records;
pub mod report;
mod scaling_stage;
pub mod stages;
mod sweep;

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use commands::{Compute, DatasetArgs, ReplayArgs, SolverTiming, TrainArgs};
use dataset::config_file::ConfigFile;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use stages::Stage;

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
/// The bench config and every config file it names, verbatim: a results folder belongs to
/// exactly these inputs (a model config edited after training would not match its weights).
pub const INPUTS_STAMP: &str = "inputs.txt";

pub struct Study {
    pub cfg: BenchConfig,
    pub dir: PathBuf,
    opts: StudyOptions,
    started: Instant,
    /// One study per results folder at a time.
    _lock: dataset::lock::FolderLock,
}

/// A trained model: which dataset, which config, where its run folder is.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainedRun {
    pub dataset_kind: DatasetKind,
    pub dataset_dir: PathBuf,
    pub model: String,
    pub config: PathBuf,
    pub run_dir: PathBuf,
    /// A further seed's run (`ModelEntry::seeds`): the model config of the entry it repeats
    /// and its seed; None for an entry's first run.
    #[serde(default)]
    pub seed_of: Option<(PathBuf, u64)>,
}

impl TrainedRun {
    /// The bench config's model entry this run trains.
    pub fn entry<'a>(&self, models: &'a [crate::config::ModelEntry]) -> &'a crate::config::ModelEntry {
        let config = self.seed_of.as_ref().map_or(&self.config, |(c, _)| c);
        models
            .iter()
            .find(|m| &m.config == config)
            .expect("a run of a configured model")
    }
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
        let mut inputs: Vec<(&str, &Path)> = vec![
            ("datasets.obstacles", &cfg.datasets.obstacles),
            ("datasets.no_obstacles", &cfg.datasets.no_obstacles),
        ];
        for m in &cfg.models {
            inputs.push(("models.config", &m.config));
            inputs.push(("models.budget", &m.budget));
        }
        inputs.push(("sweep.budget", &cfg.sweep.budget));
        for t in &cfg.timing.models {
            inputs.push(("timing.models", t));
        }
        let mut inputs_text = format!("# {}\n{text}", opts.config.display());
        for (key, path) in inputs {
            if !path.is_file() {
                bail!(
                    "{}: {key} names {}, which does not exist",
                    opts.config.display(),
                    path.display()
                );
            }
            let body = std::fs::read_to_string(path).with_context(|| format!("{}: cannot read", path.display()))?;
            inputs_text += &format!("\n# {key} = {}\n{body}", path.display());
        }
        for m in &cfg.models {
            models::ModelConfig::load(&m.config)?;
            train::TrainConfig::load(&m.budget)?;
        }
        // The sweep's window is checked here, not after hours of training.
        let history = models::ModelConfig::load(&cfg.models[0].config)?.history;
        sweep::SweepWindow::new(history, &cfg.sweep.strides, cfg.sweep.rollout_frames)
            .map_err(|e| anyhow::anyhow!("{}: {e}", opts.config.display()))?;
        let dir = opts.results_root.join(&cfg.name);
        std::fs::create_dir_all(dir.join("stages")).with_context(|| format!("{}: cannot create", dir.display()))?;
        let lock = dataset::lock::FolderLock::acquire(&dir)?;
        let stamp = dir.join(INPUTS_STAMP);
        // A study that finished no stage holds nothing: its stamp does not refuse corrected inputs.
        let finished_any = std::fs::read_dir(dir.join("stages"))
            .is_ok_and(|mut d| d.any(|e| e.is_ok_and(|e| e.path().extension().is_some_and(|x| x == "json"))));
        match std::fs::read_to_string(&stamp).map(|old| without_comments(&old) == without_comments(&inputs_text)) {
            Ok(false) if finished_any => bail!(
                "{}: this results folder was made with another bench config or other model, training or dataset \
                 configs (the ones it used are in {}); remove the folder or give the bench config another name",
                dir.display(),
                stamp.display()
            ),
            Ok(true) => {}
            _ => {
                std::fs::write(&stamp, &inputs_text).with_context(|| format!("{}", stamp.display()))?;
                std::fs::write(dir.join(CONFIG_STAMP), &text).with_context(|| format!("{}", dir.display()))?;
            }
        }
        Ok(Study {
            cfg,
            dir,
            opts,
            started: Instant::now(),
            _lock: lock,
        })
    }

    fn log(&self, line: &str) {
        let s = self.started.elapsed().as_secs();
        eprintln!("[bench {:02}:{:02}] {line}", s / 60, s % 60);
    }

    /// Runs `f` unless `stage` already has a result; stores what it returns.
    fn stage<T: Serialize + DeserializeOwned>(&self, stage: Stage, f: impl FnOnce() -> Result<T>) -> Result<T> {
        let key = stage.key();
        let path = self.dir.join("stages").join(format!("{key}.json"));
        if let Ok(text) = std::fs::read_to_string(&path)
            && let Ok(v) = serde_json::from_str(&text)
        {
            self.log(&format!("{key}: done before, kept"));
            return Ok(v);
        }
        self.log(&format!("{key}: starting"));
        let t0 = Instant::now();
        let value = f().with_context(|| format!("bench stage {key}"));
        // The allocator keeps freed tensors (GLIBC_TUNABLES): give them back, or the next
        // stage's child processes find gigabytes held here.
        models::memory::trim_heap();
        let value = value?;
        dataset::atomic::write(&path, serde_json::to_string_pretty(&value)?)?;
        let seconds = t0.elapsed().as_secs_f64();
        let times = self.dir.join("stages").join("times.csv");
        let line = format!("{key},{seconds:.1}\n");
        std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&times)
            .and_then(|mut f| std::io::Write::write_all(&mut f, line.as_bytes()))
            .with_context(|| format!("{}", times.display()))?;
        self.log(&format!("{key}: done in {seconds:.0} s"));
        Ok(value)
    }

    /// The MPM's timing on stored scenes, one per scene (`harness mpm-replay`: a process of its
    /// own, in this run, on this host; the study links no solver).
    fn mpm_replay(&self, scenes: Vec<PathBuf>, frames: Option<usize>) -> Result<Vec<Option<SolverTiming>>> {
        let out = self.dir.join("mpm-replay.json");
        self.harness(
            ReplayArgs {
                scenes,
                frames,
                out: out.clone(),
            }
            .to_args(),
        )?;
        let text = std::fs::read_to_string(&out).with_context(|| format!("{}: cannot read", out.display()))?;
        let timings = serde_json::from_str(&text).with_context(|| format!("{}: not timings", out.display()))?;
        let _ = std::fs::remove_file(&out);
        Ok(timings)
    }

    /// Runs `harness <args>` with the terminal, so its progress shows; fails on a non-zero exit.
    fn harness(&self, args: Vec<OsString>) -> Result<()> {
        let shown: Vec<String> = args.iter().map(|a| a.to_string_lossy().into_owned()).collect();
        models::memory::trim_heap();
        let status = Command::new(&self.opts.exe)
            .args(&args)
            .stdin(std::process::Stdio::null())
            .status()
            .with_context(|| format!("cannot start {}", self.opts.exe.display()))?;
        if !status.success() {
            bail!("`harness {}` failed ({status})", shown.join(" "));
        }
        Ok(())
    }

    fn generate(&self, config: &Path) -> Result<PathBuf> {
        let name = dataset::config::DatasetConfig::load(config)?.0.name;
        let out = self.opts.data_root.join(&name);
        let args = DatasetArgs {
            config: config.to_path_buf(),
            out: Some(out.clone()),
            jobs: Some(self.opts.jobs),
            shard: None,
            max_memory_gib: None,
        };
        self.harness(args.to_args())?;
        dataset::Manifest::read(&out).with_context(|| format!("{name} was generated, yet"))?;
        Ok(out)
    }

    fn train(&self, model: &Path, budget: &Path, dataset: &Path, out: &Path) -> Result<()> {
        let args = TrainArgs {
            config: model.to_path_buf(),
            budget: budget.to_path_buf(),
            dataset: dataset.to_path_buf(),
            out: Some(out.to_path_buf()),
            compute: Compute {
                device: self.opts.device_arg.clone(),
                threads: Some(self.opts.threads),
            },
            stop_after: None,
        };
        self.harness(args.to_args())
    }

    fn dataset_dir(&self, kind: DatasetKind) -> Result<PathBuf> {
        let config = match kind {
            DatasetKind::Obstacles => &self.cfg.datasets.obstacles,
            DatasetKind::NoObstacles => &self.cfg.datasets.no_obstacles,
        };
        self.stage(Stage::Dataset(kind), || self.generate(config))
    }

    /// Each model's budget, with the snapshots the equal-budget comparison reads where the
    /// bench makes one: `budgets.snapshots` of them evenly spaced, and at the smallest
    /// budget's steps.
    fn budgets(&self) -> Result<Vec<PathBuf>> {
        let Some(plan) = &self.cfg.budgets else {
            return Ok(self.cfg.models.iter().map(|m| m.budget.clone()).collect());
        };
        let smallest = self.smallest_steps()?;
        let mut out = Vec::new();
        for entry in &self.cfg.models {
            let model = models::ModelConfig::load(&entry.config)?.name;
            out.push(derive::budget(
                &entry.budget,
                &self.dir.join("configs"),
                &format!("budget-{model}"),
                |b| {
                    b.snapshot_every = (b.steps / plan.snapshots).max(1);
                    if smallest < b.steps && !b.snapshot_at.contains(&smallest) {
                        b.snapshot_at.push(smallest);
                    }
                },
            )?);
        }
        Ok(out)
    }

    /// The fewest training steps among the models' budgets.
    fn smallest_steps(&self) -> Result<u64> {
        let mut steps = Vec::new();
        for entry in &self.cfg.models {
            steps.push(train::TrainConfig::load(&entry.budget)?.steps);
        }
        Ok(steps.into_iter().min().expect("the config names a model"))
    }

    /// Every model's run on every dataset it trains on, then (second) the runs of the further
    /// seeds.
    fn train_all(&self) -> Result<(Vec<TrainedRun>, Vec<TrainedRun>)> {
        let (mut runs, mut seeds) = (Vec::new(), Vec::new());
        let budgets = self.budgets()?;
        for &kind in &self.cfg.train_on {
            let data = self.dataset_dir(kind)?;
            for (entry, budget) in self.cfg.models.iter().zip(&budgets) {
                let model = models::ModelConfig::load(&entry.config)?.name;
                runs.push(self.train_run(kind, &data, &model, &entry.config, budget, None)?);
                for &seed in &entry.seeds {
                    let name = format!("{model}-seed{seed}");
                    let configs = self.dir.join("configs");
                    let config = derive::model(&entry.config, &configs, &name, |_| Ok(()))?;
                    let budget = derive::budget(budget, &configs, &format!("budget-{name}"), |b| b.seed = seed)?;
                    let seed_of = Some((entry.config.clone(), seed));
                    seeds.push(self.train_run(kind, &data, &name, &config, &budget, seed_of)?);
                }
            }
        }
        Ok((runs, seeds))
    }

    fn train_run(
        &self,
        kind: DatasetKind,
        data: &Path,
        model: &str,
        config: &Path,
        budget: &Path,
        seed_of: Option<(PathBuf, u64)>,
    ) -> Result<TrainedRun> {
        self.stage(Stage::Train(kind, model), || {
            let run_dir = self.dir.join("runs").join(kind.label()).join(model);
            self.train(config, budget, data, &run_dir)?;
            Ok(TrainedRun {
                dataset_kind: kind,
                dataset_dir: data.to_path_buf(),
                model: model.to_string(),
                config: config.to_path_buf(),
                run_dir,
                seed_of: seed_of.clone(),
            })
        })
    }
}

/// The whole study: every stage in order, then the report. Returns the report's path.
pub fn run(opts: StudyOptions) -> Result<PathBuf> {
    let study = Study::open(opts)?;
    study.log(&format!("results in {}", study.dir.display()));
    for kind in [DatasetKind::Obstacles, DatasetKind::NoObstacles] {
        study.dataset_dir(kind)?;
    }
    let (runs, seeds) = study.train_all()?;
    let strided = study.train_strides(&runs)?;
    study.accuracy(&[runs.as_slice(), seeds.as_slice()].concat())?;
    study.predictability(&runs)?;
    study.budgets_stage(&runs)?;
    study.timing()?;
    let large = study.solver(&runs, &strided)?;
    study.sweep(&runs, &strided)?;
    study.scaling(&runs)?;
    study.stability(&runs, large.as_deref())?;
    study.physics()?;
    let report = report::write(&study.dir)?;
    study.log(&format!("report: {}", report.display()));
    Ok(report)
}

/// The inputs' text less its whole-line comments (and blank lines): a comment edited in a
/// config (a measurement recorded beside a key) leaves the study the same one. The `# key =
/// path` lines between files go too, so the same files moved elsewhere are the same inputs.
fn without_comments(text: &str) -> String {
    text.lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .collect::<Vec<_>>()
        .join("\n")
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::cell::Cell;

    /// A bench config naming small model, budget and dataset files in `dir`.
    fn config_in(dir: &Path, extra_model: &str) -> PathBuf {
        let p = |n: &str| dir.join(n).display().to_string();
        std::fs::write(
            dir.join("m.toml"),
            format!(
                "name = \"m\"\narchitecture = \"hgn\"\nmessage_passing = 1\nobstacles = \"normals\"\n{extra_model}"
            ),
        )
        .unwrap();
        std::fs::write(dir.join("b.toml"), "steps = 2\nlearning_rate = [1e-3, 1e-4]\nnoise_std = 0.0\neval_every = 1\neval_scenes = 1\neval_frame_stride = 1\neval_rollout_frames = 8\ncheckpoint_every = 1\nseed = 1\n").unwrap();
        std::fs::write(dir.join("d.toml"), "name = \"d\"\n").unwrap();
        let text = format!(
            "name = \"t\"\ntrain_on = [\"obstacles\"]\n[datasets]\nobstacles = \"{d}\"\nno_obstacles = \"{d}\"\n[[models]]\nconfig = \"{m}\"\nbudget = \"{b}\"\n\
             [accuracy]\nsplits = [\"valid\"]\nscenes = 1\nframe_stride = 1\n[timing]\nscenes = 1\nstride = 1\nseconds_per_phase = 1\nmodels = [\"{m}\"]\n\
             [solver]\ngroups_factor = 2\nscenes = 1\nframes = 8\n[sweep]\nbudget = \"{b}\"\nscenes = 1\nrollout_frames = 8\nvariants = []\nmpm = []\n\
             [scaling]\nparticles = [100]\nextents = [1]\nextent_particles = 100\nobstacles = []\nframes = 1\nmax_seconds_per_frame = 1\n\
             [stability]\nlong_factor = 2\nframes = 8\n",
            d = p("d.toml"),
            m = p("m.toml"),
            b = p("b.toml")
        );
        let path = dir.join("bench.toml");
        std::fs::write(&path, text).unwrap();
        path
    }

    fn options(config: PathBuf, root: &Path) -> StudyOptions {
        StudyOptions {
            config,
            results_root: root.join("results"),
            data_root: root.join("data"),
            exe: PathBuf::from("/nonexistent/harness"),
            threads: 1,
            jobs: 1,
            device: tch::Device::Cpu,
            device_arg: "cpu".into(),
        }
    }

    #[test]
    fn a_finished_stage_is_kept_a_failed_one_reruns_and_a_folder_of_another_config_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let config = config_in(dir.path(), "");
        let runs = Cell::new(0);
        let study = Study::open(options(config.clone(), dir.path())).unwrap();
        let failed: Result<u32> = study.stage(Stage::Timing, || {
            runs.set(runs.get() + 1);
            bail!("killed half way")
        });
        assert!(failed.is_err());
        assert!(
            !study.dir.join("stages/timing.json").exists(),
            "a failed stage leaves no result"
        );
        // A second study on the folder while the first holds it: refused, naming the holder.
        let err = Study::open(options(config.clone(), dir.path()))
            .err()
            .expect("one writer");
        assert!(err.to_string().contains("is writing this folder"), "{err}");
        drop(study);
        // Reopened (as a rerun would): the stage runs again, then is kept.
        let study = Study::open(options(config.clone(), dir.path())).unwrap();
        for _ in 0..2 {
            let v: u32 = study
                .stage(Stage::Timing, || {
                    runs.set(runs.get() + 1);
                    Ok(7)
                })
                .unwrap();
            assert_eq!(v, 7);
        }
        assert_eq!(runs.get(), 2, "the second call read the stored result");
        // The same folder with another config: refused, naming the folder.
        let text = std::fs::read_to_string(&config)
            .unwrap()
            .replace("frames = 8\n[sweep]", "frames = 9\n[sweep]");
        std::fs::write(&config, text).unwrap();
        drop(study);
        let err = Study::open(options(config, dir.path()))
            .err()
            .expect("another config is refused")
            .to_string();
        assert!(
            err.contains("another bench config") && err.contains("results/t"),
            "{err}"
        );
        // So is the same bench config after one of its model configs changed, once a stage has
        // finished; before that the folder holds nothing, and the corrected config is taken.
        let dir = tempfile::tempdir().unwrap();
        let config = config_in(dir.path(), "");
        drop(Study::open(options(config.clone(), dir.path())).unwrap());
        config_in(dir.path(), "latent = 32\n");
        let study = Study::open(options(config.clone(), dir.path())).expect("nothing finished yet");
        let _: u32 = study.stage(Stage::Timing, || Ok(1)).unwrap();
        drop(study);
        // A comment added to a config is the same study: the folder reopens.
        config_in(dir.path(), "latent = 32\n# measured: why 32\n");
        drop(Study::open(options(config.clone(), dir.path())).expect("a comment edit is the same study"));
        config_in(dir.path(), "latent = 64\n");
        assert!(
            Study::open(options(config, dir.path())).is_err(),
            "an edited model config is another study"
        );
    }

    #[test]
    fn a_missing_input_or_a_bad_model_config_is_named_before_anything_runs() {
        let dir = tempfile::tempdir().unwrap();
        let config = config_in(dir.path(), "");
        std::fs::remove_file(dir.path().join("d.toml")).unwrap();
        let err = Study::open(options(config, dir.path())).err().unwrap().to_string();
        assert!(
            err.contains("datasets.obstacles") && err.contains("d.toml") && err.contains("does not exist"),
            "{err}"
        );
        let dir = tempfile::tempdir().unwrap();
        let config = config_in(dir.path(), "widht = 3\n");
        let err = format!("{:#}", Study::open(options(config, dir.path())).err().unwrap());
        assert!(err.contains("m.toml") && err.contains("widht"), "{err}");
    }
}
