//! `harness bench models`: HGN, HGN-small and GNS timed in one run on the same machine, each
//! in its own child process (`harness bench-probe`), beside the machine's matmul ceiling; the
//! paper's ratios computed from them.

use std::path::{Path, PathBuf};
use std::process::Command;

use serde::{Deserialize, Serialize};

use crate::probe::{Phase, ProbeResult};
use commands::{Compute, ProbeArgs};
use tables::{Cell, TableBuilder};

mod ceiling;
mod markdown;
mod ratios;
pub use ratios::Ratio;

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
    use super::markdown::products_gflops;
    use super::ratios::inference_ratio;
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
