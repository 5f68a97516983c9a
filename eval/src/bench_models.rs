//! `harness bench models`: HGN, HGN-small and GNS timed in one run on the same machine, each
//! in its own child process (`harness bench-probe`), beside the machine's matmul ceiling; the
//! paper's ratios computed from them.

use std::path::{Path, PathBuf};
use std::process::Command;

use serde::{Deserialize, Serialize};

use crate::probe::{Phase, ProbeArgs, ProbeResult};
use models::runtime::Compute;
use tables::{Cell, TableBuilder};

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Case {
    pub dataset: PathBuf,
    pub model: PathBuf,
}

/// Every model on both datasets, except a ghost-particle model (which needs obstacles) on the
/// set without them.
pub fn cases(
    no_obstacles: &Path,
    obstacles: &Path,
    models: &[PathBuf],
) -> Result<Vec<Case>, dataset::config_file::ConfigError> {
    use dataset::config_file::ConfigFile;
    let mut cases = Vec::new();
    for (data, with_obstacles) in [(no_obstacles, false), (obstacles, true)] {
        for path in models {
            let ghost = models::ModelConfig::load(path)?.obstacles() == models::ObstacleInput::GhostParticles;
            if with_obstacles || !ghost {
                cases.push(Case {
                    dataset: data.to_path_buf(),
                    model: path.clone(),
                });
            }
        }
    }
    Ok(cases)
}

/// Issue 13's speed targets for HGN at ~3.6k particles on a 2-core CPU.
const HGN_INFERENCE_TARGET_MS: f64 = 30.0;
const HGN_TRAINING_TARGET_STEPS_PER_S: f64 = 10.0;
/// ... and its linear layers' products at this share of the run's plain matmul rate at least.
const HGN_PRODUCTS_TARGET_SHARE: f64 = 0.5;

/// What `ModelsBench::ceiling_table` shows, for the markdown and the report.
pub const CEILING_CAPTION: &str = "The speed ceiling: each f32 model's linear-layer FLOPs at the plain matmul's rate \
     above, the shortest a frame could take were every other stage free (training: 3x the forward's FLOPs). A target \
     beyond it needs fewer FLOPs or a faster number format, not a faster implementation. `products GFLOP/s`: the rate \
     the linear layers' matrix products themselves ran at in the profiled inference frames (their FLOPs over the \
     time inside the products, without the gathers, activations and norms around them), and its share of the \
     plain matmul's.";

/// The model configs the benchmark times, by file stem in the models folder.
pub const MODELS: [&str; 5] = ["hgn", "hgn-bf16", "hgn-small", "gns", "gns-ghost"];

pub struct BenchOptions {
    pub cases: Vec<Case>,
    pub scenes: usize,
    pub stride: usize,
    pub seconds_per_phase: f64,
    pub threads: usize,
    pub device: String,
    /// The harness executable, whose `bench-probe` subcommand measures one case.
    pub exe: PathBuf,
    /// Child logs go here.
    pub out_dir: PathBuf,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Failure {
    pub case: Case,
    pub message: String,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ModelsBench {
    pub device: String,
    pub threads: usize,
    pub matmul_gflops: f64,
    pub scenes: usize,
    pub stride: usize,
    pub seconds_per_phase: f64,
    pub results: Vec<ProbeResult>,
    pub failures: Vec<Failure>,
    /// Cases deliberately left untimed, with the reason (`untimed_reason`).
    #[serde(default)]
    pub skipped: Vec<Failure>,
    /// The machine every figure above was measured on; None in older records.
    #[serde(default)]
    pub host: Option<crate::host::Host>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Ratio {
    pub what: String,
    /// None where one side could not be measured (the reason is in `note`).
    pub value: Option<f64>,
    pub paper: f64,
    /// The paper estimated this figure rather than measured it (its GNS with ghost particles
    /// did not fit in memory).
    #[serde(default)]
    pub paper_estimated: bool,
    /// The target: at least (speed-ups) or at most (memory fractions) this; `None` for a
    /// comparison the paper reports without a claim to meet.
    pub target: Option<f64>,
    pub at_least: bool,
    pub note: String,
    /// The paired 95% interval where the ratio is one of per-frame times on common frames.
    #[serde(default)]
    pub interval: Option<(f64, f64)>,
}

impl Ratio {
    /// Whether the target was met; `None` without a value or a target.
    pub fn met(&self) -> Option<bool> {
        let (v, target) = (self.value?, self.target?);
        Some(if self.at_least { v >= target } else { v <= target })
    }

    /// ">= 7.040", or "-" for a comparison without a target.
    pub fn target_text(&self) -> String {
        match self.target {
            None => "-".into(),
            Some(t) => format!("{} {t:.3}", if self.at_least { ">=" } else { "<=" }),
        }
    }

    /// The paper's figure, marked where the paper estimated it.
    pub fn paper_text(&self) -> String {
        format!(
            "{:.3}{}",
            self.paper,
            if self.paper_estimated { " (estimated)" } else { "" }
        )
    }

    /// "2.140 [1.900, 2.410]": the value with its paired interval where it has one.
    pub fn value_text(&self) -> String {
        match (self.value, self.interval) {
            (Some(v), Some((lo, hi))) => format!("{v:.3} [{lo:.3}, {hi:.3}]"),
            (Some(v), None) => format!("{v:.3}"),
            (None, _) => "-".into(),
        }
    }

    /// Whether the target was met, with the measurement's caveat whenever there is one (a
    /// lower bound, frames skipped for memory, an estimate).
    pub fn met_text(&self) -> String {
        let verdict = match self.met() {
            None if self.target.is_none() => "-".to_string(),
            None => "n/a".into(),
            Some(true) => "yes".into(),
            Some(false) => "**no**".into(),
        };
        if self.note.is_empty() {
            verdict
        } else {
            format!("{verdict} ({})", self.note)
        }
    }
}

pub fn run(opts: &BenchOptions, matmul_gflops: f64, log: impl Fn(&str)) -> ModelsBench {
    std::fs::create_dir_all(&opts.out_dir).ok();
    let mut results = Vec::new();
    let mut failures = Vec::new();
    let mut skipped = Vec::new();
    for (i, case) in opts.cases.iter().enumerate() {
        log(&format!(
            "[{}/{}] {} on {}",
            i + 1,
            opts.cases.len(),
            case.model.display(),
            case.dataset.display()
        ));
        if let Some(message) = untimed_reason(case, &opts.device) {
            log(&format!("    not timed: {message}"));
            skipped.push(Failure {
                case: case.clone(),
                message,
            });
            continue;
        }
        match run_case(opts, case, i) {
            Ok(r) => {
                log(&format!(
                    "    inference {:.1} ms/frame, training {}",
                    r.inference.ms_per_frame,
                    r.training.as_ref().map_or_else(
                        || r.training_skipped.clone().unwrap_or("-".into()),
                        |t| format!("{:.1} ms/step", t.ms_per_frame)
                    )
                ));
                results.push(r)
            }
            Err(message) => {
                log(&format!("    failed: {message}"));
                failures.push(Failure {
                    case: case.clone(),
                    message,
                })
            }
        }
    }
    ModelsBench {
        device: opts.device.clone(),
        threads: opts.threads,
        matmul_gflops,
        scenes: opts.scenes,
        stride: opts.stride,
        seconds_per_phase: opts.seconds_per_phase,
        results,
        failures,
        skipped,
        host: Some(crate::host::Host::this()),
    }
}

/// Why `case` is not worth timing on `device`, if it is not: a bf16 model where the hardware
/// has no bf16 arithmetic times libtorch's emulation (~30x f32 on an AVX2-only CPU), not the
/// precision. An unreadable config or device is left to the probe to report.
fn untimed_reason(case: &Case, device: &str) -> Option<String> {
    use dataset::config_file::ConfigFile;
    let config = models::ModelConfig::load(&case.model).ok()?;
    let device = models::runtime::parse_device(device).ok()?;
    (config.precision == models::Precision::Bf16 && !models::runtime::native_bf16(device)).then(|| {
        "bf16 on a CPU without bf16 arithmetic (no AVX512-BF16): it would time libtorch's emulation, ~30x f32's \
         (models::runtime::native_bf16)"
            .to_string()
    })
}

fn run_case(opts: &BenchOptions, case: &Case, i: usize) -> Result<ProbeResult, String> {
    let json = opts.out_dir.join(format!("probe-{i}.json"));
    let log = opts.out_dir.join(format!("probe-{i}.log"));
    let stderr = std::fs::File::create(&log).map_err(|e| format!("{}: {e}", log.display()))?;
    let args = ProbeArgs {
        model: case.model.clone(),
        dataset: case.dataset.clone(),
        scenes: opts.scenes,
        stride: opts.stride,
        seconds_per_phase: opts.seconds_per_phase,
        out: json.clone(),
        compute: Compute {
            device: opts.device.clone(),
            threads: Some(opts.threads),
        },
    };
    let status = Command::new(&opts.exe)
        .args(args.to_args())
        .stderr(stderr)
        .status()
        .map_err(|e| format!("cannot start {}: {e}", opts.exe.display()))?;
    if !status.success() {
        let tail: String = std::fs::read_to_string(&log)
            .unwrap_or_default()
            .lines()
            .rev()
            .take(3)
            .collect::<Vec<_>>()
            .join(" | ");
        return Err(format!("probe exited with {status} ({}): {tail}", log.display()));
    }
    let text = std::fs::read_to_string(&json).map_err(|e| format!("{}: {e}", json.display()))?;
    serde_json::from_str(&text).map_err(|e| format!("{}: {e}", json.display()))
}

impl ModelsBench {
    fn find(&self, dataset: &str, model: &str) -> Option<&ProbeResult> {
        self.results.iter().find(|r| r.dataset == dataset && r.model == model)
    }

    fn datasets(&self) -> Vec<String> {
        let mut d: Vec<String> = self.results.iter().map(|r| r.dataset.clone()).collect();
        d.dedup();
        d
    }

    /// The paper's comparisons (section 4). Targets are the paper's own ratios; comparisons the
    /// paper reports without a claim to meet carry no target.
    pub fn ratios(&self) -> Vec<Ratio> {
        let mut out = Vec::new();
        for dataset in self.datasets() {
            let Some(hgn) = self.find(&dataset, "hgn") else {
                continue;
            };
            // From the dataset itself: a failed ghost-GNS probe must not turn the obstacle set's
            // comparison into the no-obstacle one (results from before the field: by the probe).
            let with_obstacles = hgn
                .with_obstacles
                .unwrap_or_else(|| self.find(&dataset, "gns-ghost").is_some());
            let comparisons: &[Paper] = if with_obstacles {
                &[
                    Paper {
                        other: "gns-ghost",
                        inference: 11.26,
                        training: 7.04,
                        is_target: true,
                    },
                    Paper {
                        other: "gns",
                        inference: 4.41,
                        training: 2.96,
                        is_target: false,
                    },
                ]
            } else {
                &[Paper {
                    other: "gns",
                    inference: 4.31,
                    training: 2.84,
                    is_target: true,
                }]
            };
            for paper in comparisons {
                if let Some(base) = self.find(&dataset, paper.other) {
                    out.extend(self.against(&dataset, hgn, base, paper));
                }
            }
            if let Some(small) = self.find(&dataset, "hgn-small") {
                out.extend(against_small(&dataset, hgn, small));
            }
        }
        out
    }

    /// HGN against one baseline: inference, training (estimated as the paper did where the
    /// ghost GNS could not be trained), and against GNS the training memory.
    fn against(&self, dataset: &str, hgn: &ProbeResult, base: &ProbeResult, paper: &Paper) -> Vec<Ratio> {
        let other = paper.other;
        let target = |v: f64| paper.is_target.then_some(v);
        let (value, interval, note) = inference_ratio(base, hgn);
        let mut out = vec![Ratio {
            what: format!("{dataset}: inference, {other} / hgn"),
            value,
            paper: paper.inference,
            paper_estimated: other == "gns-ghost",
            target: target(paper.inference),
            at_least: true,
            note,
            interval,
        }];
        let skipped = || {
            base.training_skipped
                .clone()
                .or(hgn.training_skipped.clone())
                .unwrap_or_default()
        };
        if base.training.is_none() && other == "gns-ghost" {
            // Not measurable: estimate it the way the paper did (its section 4), from
            // GNS's cost scaled by graph size, here per edge (the cost driver).
            let gns = self.find(dataset, "gns").and_then(|g| Some((g, g.training.as_ref()?)));
            if let (Some((g, gt)), Some(h)) = (gns, hgn.training.as_ref()) {
                out.push(Ratio {
                    what: format!("{dataset}: training, {other} / hgn, estimated"),
                    value: Some(gt.ms_per_frame / g.edges_mean * base.edges_mean / h.ms_per_frame),
                    paper: paper.training,
                    paper_estimated: true,
                    target: target(paper.training),
                    at_least: true,
                    note: "gns's training ms per graph edge x gns-ghost's edges".into(),
                    interval: None,
                });
            }
        }
        let partial = base.training_skipped.as_ref().map_or(String::new(), |_| {
            format!("{other} timed only on the frames that fit (the sparser ones): a lower bound")
        });
        let (value, interval, pairing) = training_ratio(base, hgn);
        let note = if base.training.is_none() {
            skipped()
        } else {
            [pairing, partial]
                .into_iter()
                .filter(|n| !n.is_empty())
                .collect::<Vec<_>>()
                .join("; ")
        };
        out.push(Ratio {
            what: format!("{dataset}: training, {other} / hgn"),
            value,
            paper: paper.training,
            paper_estimated: other == "gns-ghost",
            target: target(paper.training),
            at_least: true,
            note,
            interval,
        });
        if other == "gns" {
            // The paper's memory figures: 0.93 GB for HGN against 14.04 GB for GNS.
            let peak = |r: &ProbeResult| r.training.as_ref().and_then(|t| t.peak_mib);
            out.push(Ratio {
                what: format!("{dataset}: training peak memory, hgn / {other}"),
                value: peak(hgn).zip(peak(base)).map(|(h, b)| h / b),
                paper: 0.93 / 14.04,
                paper_estimated: false,
                target: Some(1.0 / 15.0),
                at_least: false,
                note: skipped(),
                interval: None,
            });
        }
        out
    }

    /// Where a frame's time goes on the first dataset with obstacles (`models::profile`): one
    /// row per stage, per model its inference and training ms a frame with the share of the
    /// frame. Stages nest (the network's inside a training step's forward), so shares of one
    /// column add up to more than 100% only where a stage holds others.
    pub fn profile_table(&self) -> TableBuilder {
        let dataset = self
            .results
            .iter()
            .find(|r| r.with_obstacles == Some(true))
            .map(|r| r.dataset.clone());
        let results: Vec<&ProbeResult> = self
            .results
            .iter()
            .filter(|r| Some(&r.dataset) == dataset.as_ref() && !r.inference_profile.is_empty())
            .collect();
        let mut stages: Vec<String> = Vec::new();
        for r in &results {
            for s in r.inference_profile.iter().chain(&r.training_profile) {
                if !stages.contains(&s.name) {
                    stages.push(s.name.clone());
                }
            }
        }
        // The products cut across the stages: last, after the frame they add up in.
        stages.sort_by_key(|s| s == models::profile::LINEAR_PRODUCTS);
        let mut header = vec!["stage".to_string()];
        for r in &results {
            header.push(format!("{} inference ms (share)", r.model));
            header.push(format!("{} training ms (share)", r.model));
        }
        let mut t = TableBuilder::new(&header.iter().map(String::as_str).collect::<Vec<_>>());
        for stage in &stages {
            let mut row: Vec<Cell> = vec![stage.clone().into()];
            for r in &results {
                for sections in [&r.inference_profile, &r.training_profile] {
                    row.push(profile_cell(sections, stage).into());
                }
            }
            t.row(row);
        }
        t
    }

    /// Each f32 model's speed ceiling on this machine: its linear layers' FLOPs a frame at the
    /// run's plain matmul rate, the shortest time a frame could take were every other stage
    /// free and every product as fast as a 2048^3 one (HGN's are [rows x 128] x [128 x 128],
    /// slower than that), beside the time measured. Training counts 3x the forward's FLOPs
    /// (the backward's two products per forward one). bf16 models are left out: the matmul
    /// rate is f32's.
    pub fn ceiling_table(&self) -> TableBuilder {
        let mut t = TableBuilder::new(&[
            "dataset",
            "model",
            "particles",
            "inference GFLOP/frame",
            "inference floor ms",
            "inference ms",
            "inference ms / floor",
            "training GFLOP/step",
            "training floor ms",
            "training most steps/s",
            "training steps/s",
            "products GFLOP/s",
            "products / matmul",
        ]);
        let floor = |p: &Phase| self.floor_ms(p);
        for r in self.f32_results() {
            let tr = r.training.as_ref();
            let inference_floor = floor(&r.inference);
            let products = products_gflops(r);
            t.row(vec![
                r.dataset.clone().into(),
                r.model.clone().into(),
                r.particles_mean.into(),
                r.inference.gflop_per_frame.into(),
                inference_floor.into(),
                r.inference.ms_per_frame.into(),
                (r.inference.ms_per_frame / inference_floor).into(),
                tr.map(|p| p.gflop_per_frame).into(),
                tr.map(floor).into(),
                tr.map(|p| 1e3 / floor(p)).into(),
                tr.map(|p| 1e3 / p.ms_per_frame).into(),
                products.into(),
                products.map(|g| g / self.matmul_gflops).into(),
            ]);
        }
        t
    }

    /// Whether HGN's speed targets (issue 13: inference at most 30 ms a frame, training at
    /// least 10 steps a second, at ~3.6k particles) are within the ceiling of
    /// `ceiling_table`: a target beyond it cannot be met in f32 on this machine by any
    /// implementation of the same network, only by fewer FLOPs or a faster number format.
    pub fn ceiling_notes(&self) -> Vec<String> {
        let reach = |fits: bool| {
            if fits {
                "within reach"
            } else {
                "**out of reach** in f32 here"
            }
        };
        self.f32_results()
            .filter(|r| r.model == "hgn")
            .flat_map(|r| {
                let head = format!("- hgn on {} ({:.0} particles)", r.dataset, r.particles_mean);
                let inference = self.floor_ms(&r.inference);
                let mut lines = vec![format!(
                    "{head}: inference at least {inference:.0} ms a frame at {:.0} GFLOP/s against the target's \
                     {HGN_INFERENCE_TARGET_MS:.0} ms: {}",
                    self.matmul_gflops,
                    reach(inference <= HGN_INFERENCE_TARGET_MS)
                )];
                if let Some(g) = products_gflops(r) {
                    let share = g / self.matmul_gflops;
                    lines.push(format!(
                        "{head}: the linear layers' products at {g:.0} GFLOP/s, {:.0}% of the plain matmul's, against \
                         the target's {:.0}%: {}; the whole frame's linear FLOPs at {:.0}% of it (the floor over the \
                         time measured)",
                        100.0 * share,
                        100.0 * HGN_PRODUCTS_TARGET_SHARE,
                        if share >= HGN_PRODUCTS_TARGET_SHARE {
                            "met"
                        } else {
                            "**not met**"
                        },
                        100.0 * inference / r.inference.ms_per_frame
                    ));
                }
                if let Some(t) = &r.training {
                    let most = 1e3 / self.floor_ms(t);
                    lines.push(format!(
                        "{head}: training at most {most:.1} steps a second against the target's \
                         {HGN_TRAINING_TARGET_STEPS_PER_S:.0}: {}",
                        reach(most >= HGN_TRAINING_TARGET_STEPS_PER_S)
                    ));
                }
                lines
            })
            .collect()
    }

    /// The f32 models' results, whose ceiling the f32 matmul rate sets.
    fn f32_results(&self) -> impl Iterator<Item = &ProbeResult> {
        self.results
            .iter()
            .filter(|r| r.precision == Some(models::Precision::F32) && self.matmul_gflops > 0.0)
    }

    /// The ms a phase's linear-layer FLOPs take at the run's plain matmul rate.
    fn floor_ms(&self, phase: &Phase) -> f64 {
        phase.gflop_per_frame / self.matmul_gflops * 1e3
    }

    pub fn markdown(&self) -> String {
        let mut s = format!(
            "# Model benchmark\n\n{} thread(s) on {} ({}); plain 2048^3 f32 matmul: **{:.0} GFLOP/s**. Up to {} validation \
             (inference) and {} training scenes per dataset, every {}th frame, taken round the scenes until a phase has \
             spent {:.0} s. Untrained weights: time and memory do not depend on them. An inference ratio is paired over \
             the frames both models timed, with its 95% interval.\n\n",
            self.threads,
            self.device,
            self.host.as_ref().map_or("host not recorded".into(), |h| h.describe()),
            self.matmul_gflops,
            self.scenes,
            self.scenes,
            self.stride,
            self.seconds_per_phase
        );
        s += &self.results_table().markdown();
        let mut t = TableBuilder::new(&["ratio", "here", "paper", "target", "met"]);
        for r in self.ratios() {
            t.row(vec![
                r.what.clone().into(),
                r.value_text().into(),
                r.paper_text().into(),
                r.target_text().into(),
                r.met_text().into(),
            ]);
        }
        s += "\n";
        s += &t.markdown();
        let ceiling = self.ceiling_table();
        if !ceiling.is_empty() {
            s += &format!("\n{CEILING_CAPTION}\n\n");
            s += &ceiling.markdown();
            s += "\n";
            for line in self.ceiling_notes() {
                s += &format!("{line}\n");
            }
        }
        let profile = self.profile_table();
        if !profile.is_empty() {
            s += "\nWhere a frame's time goes (each stage timed on its own, over some of the timed frames):\n\n";
            s += &profile.markdown();
        }
        s += &self.notes();
        s
    }

    /// One row per model and dataset: graph sizes, inference and training time and memory.
    fn results_table(&self) -> TableBuilder {
        let mut t = TableBuilder::new(&[
            "dataset",
            "model",
            "particles",
            "graph nodes",
            "graph edges",
            "inference frames",
            "ms/frame",
            "GFLOP/s",
            "peak MiB",
            "training frames",
            "ms/step",
            "GFLOP/s (3x forward FLOPs)",
            "peak MiB",
        ]);
        for r in &self.results {
            let training: [String; 4] = match &r.training {
                Some(t) => [
                    t.frames.to_string(),
                    format!("{:.1} ± {:.1}", t.ms_per_frame, t.ms_std),
                    format!("{:.0}", t.achieved_gflops),
                    fixed(t.peak_mib, 0),
                ],
                None => [
                    "0".into(),
                    r.training_estimate_gib
                        .map_or("-".into(), |g| format!("would need {g:.1} GiB")),
                    "-".into(),
                    "-".into(),
                ],
            };
            let inference = [
                r.dataset.clone(),
                r.model.clone(),
                format!("{:.0}", r.particles_mean),
                format!("{:.0}", r.nodes_mean),
                format!("{:.0}", r.edges_mean),
                r.inference.frames.to_string(),
                format!("{:.1} ± {:.1}", r.inference.ms_per_frame, r.inference.ms_std),
                format!("{:.0}", r.inference.achieved_gflops),
                fixed(r.inference.peak_mib, 0),
            ];
            t.row(inference.into_iter().chain(training).map(Cell::from).collect());
        }
        t
    }

    /// The frames a phase skipped and the cases that failed, as a markdown list.
    fn notes(&self) -> String {
        let mut s = String::new();
        let notes: Vec<String> = self
            .results
            .iter()
            .flat_map(|r| {
                let memory = [("inference", &r.inference_memory), ("training", &r.training_memory)]
                    .map(|(phase, c)| (phase, c.and_then(|c| c.text())));
                [
                    ("inference", r.inference_skipped.clone()),
                    ("training", r.training_skipped.clone()),
                ]
                .into_iter()
                .chain(memory)
                .filter_map(move |(phase, n)| n.map(|n| format!("- {} on {}, {phase}: {n}\n", r.model, r.dataset)))
            })
            .collect();
        if !notes.is_empty() {
            s += "\n";
            s += &notes.concat();
        }
        for line in self.case_notes() {
            s += &format!("\n{line}\n");
        }
        s
    }

    /// One markdown bullet per case that failed or was not timed, with why.
    pub fn case_notes(&self) -> Vec<String> {
        let failed = self.failures.iter().map(|f| (f, ""));
        let skipped = self.skipped.iter().map(|f| (f, "not timed: "));
        failed
            .chain(skipped)
            .map(|(f, what)| {
                format!(
                    "- {} on {}: {what}{}",
                    f.case.model.display(),
                    f.case.dataset.display(),
                    f.message
                )
            })
            .collect()
    }
}

/// The paper's figures for one comparison of HGN against a baseline (section 4).
struct Paper {
    other: &'static str,
    /// Its inference and training speed-ups of HGN over `other`.
    inference: f64,
    training: f64,
    /// Whether the study must meet them (the paper claims them) or only reports them.
    is_target: bool,
}

/// `num`'s inference time over `den`'s (`paired_ratio`).
fn inference_ratio(num: &ProbeResult, den: &ProbeResult) -> (Option<f64>, Option<(f64, f64)>, String) {
    let means = num.inference.ms_per_frame / den.inference.ms_per_frame;
    paired_ratio(&num.inference_frames, &den.inference_frames, means)
}

/// `num`'s training step time over `den`'s; nothing where either has no training phase.
fn training_ratio(num: &ProbeResult, den: &ProbeResult) -> (Option<f64>, Option<(f64, f64)>, String) {
    match num.training.as_ref().zip(den.training.as_ref()) {
        None => (None, None, String::new()),
        Some((a, b)) => paired_ratio(
            &num.training_frames,
            &den.training_frames,
            a.ms_per_frame / b.ms_per_frame,
        ),
    }
}

/// The geometric mean of per-frame time ratios over the (scene, frame) pairs both timed, with
/// its paired 95% interval: a slow model's phase stops after fewer frames, the first and most
/// compact ones, so means over each model's own frames would set different frames side by
/// side. Records without per-frame times give `means`, the ratio of the means, and say so.
fn paired_ratio(
    num: &[(usize, usize, f64)],
    den: &[(usize, usize, f64)],
    means: f64,
) -> (Option<f64>, Option<(f64, f64)>, String) {
    let (mut a, mut b) = (Vec::new(), Vec::new());
    for &(i, t, ms) in num {
        if let Some(&(_, _, other)) = den.iter().find(|f| (f.0, f.1) == (i, t)) {
            a.push(ms);
            b.push(other);
        }
    }
    if a.is_empty() {
        return (Some(means), None, "means over each model's own frames".into());
    }
    let r = crate::paired::PairedRatio::of(&a, &b);
    (
        Some(r.ratio),
        r.interval,
        format!("paired over the {} frames both timed", r.scenes),
    )
}

/// HGN against HGN-small: the paper's speed-ups, reported without a target.
fn against_small(dataset: &str, hgn: &ProbeResult, small: &ProbeResult) -> [Ratio; 2] {
    [
        {
            let (value, interval, note) = inference_ratio(hgn, small);
            Ratio {
                what: format!("{dataset}: inference, hgn / hgn-small"),
                value,
                paper: 1.35,
                paper_estimated: false,
                target: None,
                at_least: true,
                note,
                interval,
            }
        },
        {
            let (value, interval, note) = training_ratio(hgn, small);
            Ratio {
                what: format!("{dataset}: training, hgn / hgn-small"),
                value,
                paper: 1.41,
                paper_estimated: false,
                target: None,
                at_least: true,
                note,
                interval,
            }
        },
    ]
}

/// `v` with `p` decimals, "-" where absent.
fn fixed(v: Option<f64>, p: usize) -> String {
    v.map_or("-".to_string(), |x| format!("{x:.p$}"))
}

/// The rate of the linear layers' products in the profiled inference frames: their FLOPs over
/// the time inside them (`profile::LINEAR_PRODUCTS`); None for records without either.
fn products_gflops(r: &ProbeResult) -> Option<f64> {
    let gflop = r.inference_profile_gflop?;
    let products = r
        .inference_profile
        .iter()
        .find(|s| s.name == models::profile::LINEAR_PRODUCTS)?;
    (products.ms > 0.0).then(|| gflop / (products.ms / 1e3))
}

/// A stage's ms per profiled frame and its share of the frame, "-" where it did not run.
fn profile_cell(sections: &[models::profile::Section], stage: &str) -> String {
    let frame = sections.iter().find(|s| s.name == models::profile::FRAME);
    match (sections.iter().find(|s| s.name == stage), frame) {
        (Some(s), Some(f)) if f.calls > 0 && f.ms > 0.0 => {
            format!("{:.1} ({:.0}%)", s.ms / f.calls as f64, 100.0 * s.ms / f.ms)
        }
        _ => "-".into(),
    }
}

pub fn write(bench: &ModelsBench, out_dir: &Path) -> std::io::Result<()> {
    std::fs::create_dir_all(out_dir)?;
    std::fs::write(
        out_dir.join("models.json"),
        serde_json::to_string_pretty(bench).expect("serialises"),
    )?;
    std::fs::write(out_dir.join("models.md"), bench.markdown())
}

/// Probe and benchmark records for the report's tests.
#[cfg(any(test, feature = "fixtures"))]
pub mod fixtures {
    use super::*;
    use crate::probe::ProbeResult;

    fn phase(ms: f64, mib: f64) -> Phase {
        Phase {
            frames: 4,
            ms_per_frame: ms,
            ms_std: 0.0,
            gflop_per_frame: 1.0,
            achieved_gflops: 1.0,
            peak_mib: Some(mib),
        }
    }

    /// A frame of `ms`: a graph stage of a quarter of it, the network's of the rest.
    fn profile(ms: f64) -> Vec<models::profile::Section> {
        let section = |name: &str, ms: f64| models::profile::Section {
            name: name.into(),
            ms: 2.0 * ms,
            calls: 2,
        };
        vec![
            section("graph", 0.25 * ms),
            section("network", 0.75 * ms),
            section(models::profile::FRAME, ms),
            section(models::profile::LINEAR_PRODUCTS, 0.5 * ms),
        ]
    }

    pub fn result(model: &str, infer_ms: f64, train: Option<f64>, skipped: Option<&str>) -> ProbeResult {
        ProbeResult {
            model: model.into(),
            dataset: "quick".into(),
            with_obstacles: Some(true),
            device: "cpu".into(),
            threads: 2,
            precision: Some(models::Precision::F32),
            parameters: 1,
            particles_mean: 1.0,
            nodes_mean: 1.0,
            edges_mean: 100.0,
            inference: phase(infer_ms, 10.0),
            inference_skipped: None,
            training: train.map(|ms| phase(ms, 100.0)),
            training_skipped: skipped.map(str::to_string),
            training_estimate_gib: None,
            inference_profile: profile(infer_ms),
            training_profile: train.map_or(vec![], profile),
            inference_profile_gflop: Some(8.0),
            inference_frames: vec![],
            training_frames: vec![],
            inference_memory: None,
            training_memory: None,
        }
    }

    /// A benchmark record of these probe results on 2 CPU threads.
    pub fn bench_of(results: Vec<ProbeResult>) -> ModelsBench {
        ModelsBench {
            device: "cpu".into(),
            threads: 2,
            matmul_gflops: 100.0,
            scenes: 1,
            stride: 1,
            seconds_per_phase: 1.0,
            results,
            failures: vec![],
            skipped: vec![],
            host: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::fixtures::{bench_of, result};
    use super::*;

    #[test]
    fn the_ratio_table_keeps_every_caveat_and_marks_the_papers_estimates() {
        // GNS timed on the frames that fit only (a lower bound) and the ghost GNS's probe
        // failed: the obstacle set still gets the obstacle set's comparisons.
        let bench = bench_of(vec![
            result("hgn", 10.0, Some(20.0), None),
            result("gns", 50.0, Some(100.0), Some("2 frames need 30 GiB")),
        ]);
        let ratios = bench.ratios();
        let training = ratios
            .iter()
            .find(|r| r.what == "quick: training, gns / hgn")
            .expect("the training ratio");
        assert_eq!(training.value, Some(5.0));
        assert_eq!(
            training.paper, 2.96,
            "the obstacle set's figure, not the no-obstacle set's 2.84"
        );
        assert!(training.met_text().contains("lower bound"), "{}", training.met_text());
        let md = bench.markdown();
        assert!(md.contains("a lower bound"), "{md}");
        let with_ghost = ModelsBench {
            results: vec![
                result("hgn", 10.0, Some(20.0), None),
                result("gns-ghost", 80.0, None, Some("would need 40 GiB")),
            ],
            ..bench
        };
        let ghost = with_ghost.ratios();
        let inference = ghost
            .iter()
            .find(|r| r.what == "quick: inference, gns-ghost / hgn")
            .expect("the ghost ratio");
        assert_eq!(inference.paper_text(), "11.260 (estimated)");
        assert!(with_ghost.markdown().contains("n/a (would need 40 GiB)"));
    }

    #[test]
    fn the_ceiling_is_the_flops_at_the_matmul_rate_and_names_the_targets_it_rules_out() {
        // At 100 GFLOP/s (bench_of) a 4 GFLOP inference frame takes at least 40 ms, beyond the
        // 30 ms target whatever was measured (50 ms); a 6 GFLOP training step allows at most
        // 16.7 steps a second, within the target's 10 though 200 ms a step was measured.
        let mut hgn = result("hgn", 50.0, Some(200.0), None);
        hgn.inference.gflop_per_frame = 4.0;
        hgn.training.as_mut().expect("trained").gflop_per_frame = 6.0;
        // The f32 matmul says nothing of a bf16 network's ceiling, nor of a record that does
        // not say its precision.
        let mut bf16 = result("hgn", 20.0, Some(30.0), None);
        bf16.precision = Some(models::Precision::Bf16);
        bf16.dataset = "bf16-set".into();
        let mut old = result("hgn", 20.0, Some(30.0), None);
        old.precision = None;
        old.dataset = "old-set".into();
        let bench = bench_of(vec![hgn, bf16, old]);
        let notes = bench.ceiling_notes();
        assert_eq!(notes.len(), 3, "inference, products, training: {notes:?}");
        assert!(
            notes[0].contains("at least 40 ms") && notes[0].contains("out of reach"),
            "{}",
            notes[0]
        );
        assert!(
            notes[2].contains("at most 16.7 steps") && notes[2].contains("within reach"),
            "{}",
            notes[2]
        );
        let table = bench.ceiling_table().markdown();
        assert!(
            table.contains("| quick ") && !table.contains("bf16-set") && !table.contains("old-set"),
            "{table}"
        );
        assert!(bench.markdown().contains(CEILING_CAPTION));
    }

    #[test]
    fn the_products_rate_is_their_flops_over_their_own_time_against_half_the_matmul() {
        // Two profiled frames of 4 GFLOP each (8 in all) at 100 GFLOP/s (bench_of): products
        // that took 80 ms in all ran at the matmul's rate; 320 ms, at a quarter of it.
        let with_products = |dataset: &str, frame_ms: f64, products_ms: f64| {
            let mut r = result("hgn", frame_ms, None, None);
            r.dataset = dataset.into();
            r.inference.gflop_per_frame = 4.0;
            r.inference_profile_gflop = Some(8.0);
            let products = r
                .inference_profile
                .iter_mut()
                .find(|s| s.name == models::profile::LINEAR_PRODUCTS)
                .expect("the fixture profiles the products");
            products.ms = products_ms;
            r
        };
        let mut old = with_products("old-set", 50.0, 80.0);
        old.inference_profile_gflop = None;
        let bench = bench_of(vec![
            with_products("fast-set", 50.0, 80.0),
            with_products("slow-set", 500.0, 320.0),
            old,
        ]);
        assert_eq!(products_gflops(&bench.results[0]), Some(100.0));
        assert_eq!(products_gflops(&bench.results[1]), Some(25.0));
        assert_eq!(products_gflops(&bench.results[2]), None, "a record without the FLOPs");
        let notes = bench.ceiling_notes();
        let products: Vec<&String> = notes.iter().filter(|n| n.contains("products")).collect();
        assert_eq!(products.len(), 2, "{notes:?}");
        // The frame's share: the 40 ms floor over 50 and 500 ms measured.
        let says = |note: &str, parts: &[&str]| assert!(parts.iter().all(|p| note.contains(p)), "{note}");
        says(products[0], &["100 GFLOP/s, 100%", ": met", "at 80%"]);
        says(products[1], &["25 GFLOP/s, 25%", "**not met**", "at 8%"]);
        // The products' row comes last in the profile table, after the frame it adds up in.
        let table = bench.profile_table().markdown();
        let last_row = table.lines().last().expect("rows");
        assert!(
            last_row.starts_with(&format!("| {}", models::profile::LINEAR_PRODUCTS)),
            "{table}"
        );
    }

    #[test]
    fn bf16_is_left_untimed_where_the_cpu_only_emulates_it() {
        let case = |model: &str| Case {
            dataset: "data/quick".into(),
            model: Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../configs/model")
                .join(model),
        };
        let emulated = !models::runtime::native_bf16(tch::Device::Cpu);
        let reason = untimed_reason(&case("hgn-bf16.toml"), "cpu");
        assert_eq!(reason.is_some(), emulated, "{reason:?}");
        assert_eq!(untimed_reason(&case("hgn.toml"), "cpu"), None, "f32 is always timed");
        let bench = ModelsBench {
            skipped: vec![Failure {
                case: case("hgn-bf16.toml"),
                message: "emulated".into(),
            }],
            ..bench_of(vec![result("hgn", 10.0, Some(20.0), None)])
        };
        let md = bench.markdown();
        assert!(md.contains("hgn-bf16.toml on data/quick: not timed: emulated"), "{md}");
    }

    #[test]
    fn an_inference_ratio_pairs_the_frames_both_models_timed() {
        // GNS timed only the first 2 frames, on which it took 4x HGN's time; HGN timed 4, the
        // later ones far cheaper. Paired, the ratio is 4 exactly; the means would say 7.2.
        let mut hgn = result("hgn", 0.0, None, None);
        hgn.inference_frames = vec![(0, 5, 10.0), (1, 5, 12.0), (0, 6, 1.0), (1, 6, 1.5)];
        hgn.inference.ms_per_frame = 6.125;
        let mut gns = result("gns", 0.0, None, None);
        gns.inference_frames = vec![(0, 5, 40.0), (1, 5, 48.0)];
        gns.inference.ms_per_frame = 44.0;
        let (value, interval, note) = inference_ratio(&gns, &hgn);
        assert!((value.unwrap() - 4.0).abs() < 1e-12, "{value:?}");
        let (lo, hi) = interval.unwrap();
        assert!((lo - 4.0).abs() < 1e-9 && (hi - 4.0).abs() < 1e-9, "{interval:?}");
        assert_eq!(note, "paired over the 2 frames both timed");
        // Records without per-frame times fall back to the means, and say so.
        let (old, none, note) = inference_ratio(&result("gns", 80.0, None, None), &result("hgn", 10.0, None, None));
        assert_eq!((old, none), (Some(8.0), None));
        assert_eq!(note, "means over each model's own frames");
    }
}
