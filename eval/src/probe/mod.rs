//! Timing and memory of one model on one dataset, measured the paper's way (section 4):
//! inference ms per frame of Algorithm 1 (features, graph, network, update) over validation
//! scenes, and training ms per iteration over frames of fixed training scenes, each with the
//! process's peak memory above its baseline. Run in a child process per model, so peaks and
//! caches of one model never colour another's.

use std::path::Path;
use std::time::Instant;

use dataset::config_file::ConfigFile;

use commands::ProbeArgs;
use dataset::{Manifest, Scene};
use models::ghost::GhostSelector;
use models::memory::{self, Pass};
use models::metrics::true_accelerations;
use models::profile;
use models::trajectory::EvalScene;
use models::{Device, History, LearnedSimulator, ModelConfig, Normaliser};
use serde::{Deserialize, Serialize};
use train::adam::Adam;
use train::{UpdateSettings, fit_to_dataset, update};

use crate::matmul::sync;

mod phase_memory;
pub use phase_memory::MemoryCheck;
use phase_memory::PhaseMemory;

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Phase {
    pub frames: usize,
    pub ms_per_frame: f64,
    /// Standard deviation of the per-frame times.
    pub ms_std: f64,
    /// Linear-layer FLOPs per frame (training: 3x the forward's, the usual backward estimate).
    pub gflop_per_frame: f64,
    pub achieved_gflops: f64,
    /// Peak resident memory above the process's baseline during the phase (CPU only), freed
    /// blocks the allocator keeps for the next frame included, as in a rollout.
    pub peak_mib: Option<f64>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ProbeResult {
    pub model: String,
    pub dataset: String,
    /// Whether the dataset has obstacles (which of the paper's comparisons applies to it).
    #[serde(default)]
    pub with_obstacles: Option<bool>,
    pub device: String,
    pub threads: usize,
    /// What the network computed in; absent from records made before it was kept.
    #[serde(default)]
    pub precision: Option<models::Precision>,
    pub parameters: i64,
    pub particles_mean: f64,
    /// Graph nodes and edges per frame, means over the inference frames.
    pub nodes_mean: f64,
    pub edges_mean: f64,
    pub inference: Phase,
    /// Frames not timed because they would not fit in memory, with what they would need.
    pub inference_skipped: Option<String>,
    pub training: Option<Phase>,
    /// Why training was not measured (it would not fit), with the memory it would need.
    pub training_skipped: Option<String>,
    pub training_estimate_gib: Option<f64>,
    /// Where an inference frame's time goes (`models::profile`), over some of the timed frames.
    #[serde(default)]
    pub inference_profile: Vec<profile::Section>,
    /// The same for training steps.
    #[serde(default)]
    pub training_profile: Vec<profile::Section>,
    /// The linear layers' GFLOP over all the profiled inference frames: with the profile's
    /// `LINEAR_PRODUCTS` time, the rate their products ran at. Absent from older records.
    #[serde(default)]
    pub inference_profile_gflop: Option<f64>,
    /// Each timed inference frame: (scene index, frame, ms), so that two models are compared
    /// on the frames both timed. Empty in older records.
    #[serde(default)]
    pub inference_frames: Vec<(usize, usize, f64)>,
    /// The same for the training steps, on training scenes.
    #[serde(default)]
    pub training_frames: Vec<(usize, usize, f64)>,
    /// Each phase's frames measured against the memory estimate that admitted them.
    #[serde(default)]
    pub inference_memory: Option<MemoryCheck>,
    #[serde(default)]
    pub training_memory: Option<MemoryCheck>,
}

/// `harness bench-probe`: times the model of `args` (inference and training) and writes the
/// result to its `out`.
pub fn run_probe(args: &ProbeArgs) -> anyhow::Result<()> {
    let device = models::runtime::setup(&args.compute)?;
    let config = ModelConfig::load(&args.model)?;
    let opts = ProbeOptions {
        scenes: args.scenes,
        stride: args.stride,
        device,
        threads: args.compute.threads(),
        train: true,
        seconds_per_phase: args.seconds_per_phase,
    };
    let result = probe(config, &args.dataset, &opts)?;
    dataset::atomic::write(&args.out, serde_json::to_string_pretty(&result)?)?;
    Ok(())
}

pub struct ProbeOptions {
    pub scenes: usize,
    /// Every `stride`-th frame is timed.
    pub stride: usize,
    pub device: Device,
    pub threads: usize,
    pub train: bool,
    /// A phase stops taking frames once it has spent this long (and timed at least 3): frames
    /// go round the scenes, so a cut keeps every scene in the sample.
    pub seconds_per_phase: f64,
}

/// (scene, frame) pairs to time: every `stride`-th predictable frame of each scene, taken
/// round the scenes (each scene's first frame, then each one's second, ...).
fn schedule(scenes: &[EvalScene], m: usize, stride: usize) -> Vec<(usize, usize)> {
    let per_scene: Vec<Vec<usize>> = scenes
        .iter()
        .map(|s| (m..s.frames.saturating_sub(1)).step_by(stride.max(1)).collect())
        .collect();
    let rounds = per_scene.iter().map(Vec::len).max().unwrap_or(0);
    (0..rounds)
        .flat_map(|r| {
            per_scene
                .iter()
                .enumerate()
                .filter_map(move |(i, f)| f.get(r).map(|&t| (i, t)))
        })
        .collect()
}

fn out_of_time(spent_ms: &[f64], opts: &ProbeOptions) -> bool {
    spent_ms.len() >= 3 && spent_ms.iter().sum::<f64>() / 1e3 > opts.seconds_per_phase
}

#[derive(Debug, thiserror::Error)]
pub enum ProbeError {
    #[error(transparent)]
    Dataset(#[from] dataset::DatasetError),
    #[error("{0}: no validation scenes to time on")]
    NoScenes(String),
}

impl Phase {
    /// From per-frame milliseconds and the FLOPs of all of them.
    fn of(times: &[f64], flops: f64, peak_mib: Option<f64>) -> Phase {
        let k = times.len().max(1) as f64;
        let (ms, ms_std) = mean_std(times);
        Phase {
            frames: times.len(),
            ms_per_frame: ms,
            ms_std,
            gflop_per_frame: flops / k / 1e9,
            achieved_gflops: flops / k / 1e9 / (ms / 1e3),
            peak_mib,
        }
    }
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len().max(1) as f64;
    let mean = v.iter().sum::<f64>() / n;
    (mean, (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt())
}

pub fn probe(config: ModelConfig, dataset_dir: &Path, opts: &ProbeOptions) -> Result<ProbeResult, ProbeError> {
    let manifest = Manifest::read(dataset_dir)?;
    let config = fit_to_dataset(config, &manifest);
    let load = |paths: &[std::path::PathBuf]| -> Result<Vec<_>, ProbeError> {
        paths
            .iter()
            .take(opts.scenes)
            .map(|p| Ok(EvalScene::of(Scene::read(&dataset_dir.join(p))?)))
            .collect()
    };
    let (valid, train) = (load(&manifest.valid)?, load(&manifest.train)?);
    if valid.is_empty() {
        return Err(ProbeError::NoScenes(dataset_dir.display().to_string()));
    }
    tch::manual_seed(0);
    let model = LearnedSimulator::new(config.clone(), Normaliser::from_stats(&manifest.stats), opts.device);

    let limit = dataset::resources::default_limit_gib();
    let on_cpu = opts.device == Device::Cpu;
    let inference_estimate = if on_cpu {
        memory::estimate_densest_frame(&model, &valid[0], Pass::Inference)
    } else {
        None
    };
    let ghosts: Vec<_> = valid.iter().map(|s| model.ghost_selector(&s.statics)).collect();
    let mut timing = time_inference(&model, &valid, &ghosts, opts, inference_estimate.as_ref(), limit);
    let (inference_profile, profile_flops) = profile_inference(
        &model,
        &valid,
        &ghosts,
        (&timing.timed, &timing.times),
        &mut timing.memory,
        opts,
    );
    let (times, sizes) = (&timing.times, timing.sizes);
    let inference = timing.phase;
    let k = times.len().max(1) as f64;
    let inference_note = timing.memory.note(times.len());
    let inference_memory = timing.memory.check();

    let (mut training, mut training_skipped, mut training_estimate_gib) = (None, None, None);
    let (mut training_profile, mut training_frames, mut training_memory) = (Vec::new(), Vec::new(), None);
    if opts.train && !train.is_empty() {
        let estimate = if opts.device == Device::Cpu {
            memory::estimate_densest_frame(&model, &train[0], Pass::Training { checkpoint: false })
        } else {
            None
        };
        training_estimate_gib = estimate.as_ref().map(|e| e.predicted_gib());
        let timing = time_training(&model, &train, opts, estimate.as_ref(), limit);
        training_skipped = timing.memory.note(timing.phase.as_ref().map_or(0, |p| p.frames));
        training_memory = timing.memory.check();
        training = timing.phase;
        training_profile = timing.profile;
        training_frames = timing.frames;
    }
    Ok(ProbeResult {
        model: config.name.clone(),
        dataset: manifest.name.clone(),
        with_obstacles: Some(manifest.with_obstacles),
        device: models::runtime::device_name(opts.device),
        threads: opts.threads,
        precision: Some(config.precision),
        parameters: model.parameters(),
        particles_mean: sizes[0] / k,
        nodes_mean: sizes[1] / k,
        edges_mean: sizes[2] / k,
        inference,
        inference_skipped: inference_note,
        training,
        training_skipped,
        training_estimate_gib,
        inference_profile,
        training_profile,
        inference_profile_gflop: Some(profile_flops / 1e9),
        inference_frames: timing
            .timed
            .iter()
            .zip(&timing.times)
            .map(|(&(i, t), &ms)| (i, t, ms))
            .collect(),
        training_frames,
        inference_memory,
        training_memory,
    })
}

/// Frames profiled after the timings (a profile on a GPU synchronises every stage), spread
/// over the timed ones: a scene's first frames are its most compact, hence its cheapest.
const PROFILED_FRAMES: usize = 8;

/// A third of a phase's time at most (GNS's frames take seconds each), and one frame at least:
/// `times_ms` are the timed frames' own.
fn profiled(timed: &[(usize, usize)], times_ms: &[f64], seconds_per_phase: f64) -> Vec<(usize, usize)> {
    let mut spent_ms = 0.0;
    let mut out = Vec::new();
    for k in (0..timed.len()).step_by(timed.len().div_ceil(PROFILED_FRAMES).max(1)) {
        if !out.is_empty() && spent_ms > 1e3 * seconds_per_phase / 3.0 {
            break;
        }
        spent_ms += times_ms.get(k).copied().unwrap_or(0.0);
        out.push(timed[k]);
    }
    out
}

/// The stages of Algorithm 1 on some of the timed frames, each stage timed on its own, and
/// the linear layers' FLOPs over those frames.
fn profile_inference(
    model: &LearnedSimulator,
    scenes: &[EvalScene],
    ghosts: &[Option<GhostSelector>],
    (timed, times_ms): (&[(usize, usize)], &[f64]),
    memory: &mut PhaseMemory,
    opts: &ProbeOptions,
) -> (Vec<profile::Section>, f64) {
    let m = model.config.history;
    let _ = models::fcn::take_flops();
    profile::start(opts.device);
    for (i, t) in profiled(timed, times_ms, opts.seconds_per_phase) {
        memory.make_room_for((i, t));
        let mut history = History::from_frames(&scenes[i].window(t, m));
        profile::section(profile::FRAME, || {
            let a = model.accelerations(&scenes[i].statics, &history, ghosts[i].as_ref());
            history.advance(&a);
        });
    }
    (profile::stop(), models::fcn::take_flops())
}

/// The inference phase's timed frames and what they cost.
struct InferenceTiming {
    phase: Phase,
    /// Each timed frame's ms and its (scene, frame).
    times: Vec<f64>,
    timed: Vec<(usize, usize)>,
    /// Particles, graph nodes and graph edges summed over the timed frames.
    sizes: [f64; 3],
    memory: PhaseMemory,
}

/// Times one prediction per scheduled frame until the phase's time is spent, skipping frames
/// whose predicted memory would pass `limit_gib`; one untimed frame first.
fn time_inference(
    model: &LearnedSimulator,
    scenes: &[EvalScene],
    ghosts: &[Option<GhostSelector>],
    opts: &ProbeOptions,
    estimate: Option<&memory::MemoryEstimate>,
    limit_gib: f64,
) -> InferenceTiming {
    let m = model.config.history;
    let mut warmed_up = false;
    // Frames run back to back, as in a rollout or the trainer: a return of freed memory before
    // each would time the page faults of its first touch (measured: HGN's inference ~1.8x), so
    // the memory is handed back only where a frame would not fit otherwise.
    let mut memory = PhaseMemory::start(opts.device, limit_gib);
    let (mut times, mut timed, mut sizes) = (Vec::new(), Vec::new(), [0.0; 3]);
    for (i, t) in schedule(scenes, m, opts.stride) {
        let (scene, ghosts) = (&scenes[i], &ghosts[i]);
        if out_of_time(&times, opts) {
            break;
        }
        let mut history = History::from_frames(&scene.window(t, m));
        let p = model.prepare(&scene.statics, &history, [0.0; 3], ghosts.as_ref());
        if !memory.admits(estimate, &p, (i, t)) {
            continue;
        }
        sizes[0] += scene.particles as f64;
        sizes[1] += p.nodes() as f64;
        sizes[2] += p.edges() as f64;
        drop(p);
        if !warmed_up {
            // First allocations and kernel choices stay out of the timings.
            let _ = model.accelerations(&scene.statics, &history, ghosts.as_ref());
            models::fcn::take_flops();
            warmed_up = true;
        }
        let start = Instant::now();
        let a = model.accelerations(&scene.statics, &history, ghosts.as_ref());
        history.advance(&a);
        sync(opts.device);
        times.push(start.elapsed().as_secs_f64() * 1e3);
        timed.push((i, t));
        memory.after_frame();
    }
    InferenceTiming {
        phase: Phase::of(&times, models::fcn::take_flops(), memory.peak_mib()),
        times,
        timed,
        sizes,
        memory,
    }
}

/// The training phase: its summary (None where no step fitted), the steps skipped for memory,
/// the profile, and each timed step's (scene, frame, ms).
struct TrainingTiming {
    phase: Option<Phase>,
    memory: PhaseMemory,
    profile: Vec<profile::Section>,
    frames: Vec<(usize, usize, f64)>,
}

/// Times training steps on the frames whose predicted memory fits `limit_gib` (all of them
/// where there is no estimate).
fn time_training(
    model: &LearnedSimulator,
    scenes: &[EvalScene],
    opts: &ProbeOptions,
    estimate: Option<&memory::MemoryEstimate>,
    limit_gib: f64,
) -> TrainingTiming {
    let m = model.config.history;
    let mut adam = Adam::new(&model.vs);
    models::fcn::take_flops();
    let mut memory = PhaseMemory::start(opts.device, limit_gib);
    let (mut times, mut timed) = (Vec::new(), Vec::new());
    let ghosts: Vec<_> = scenes.iter().map(|s| model.ghost_selector(&s.statics)).collect();
    for (i, t) in schedule(scenes, m, opts.stride) {
        let (scene, ghosts) = (&scenes[i], &ghosts[i]);
        if out_of_time(&times, opts) {
            break;
        }
        if estimate.is_some() {
            let history = History::from_frames(&scene.window(t, m));
            let p = model.prepare(&scene.statics, &history, [0.0; 3], ghosts.as_ref());
            if !memory.admits(estimate, &p, (i, t)) {
                continue;
            }
        }
        let start = Instant::now();
        train_on(model, &mut adam, scene, ghosts.as_ref(), t);
        sync(opts.device);
        times.push(start.elapsed().as_secs_f64() * 1e3);
        timed.push((i, t));
        memory.after_frame();
    }
    let flops = 3.0 * models::fcn::take_flops();
    let phase = (!times.is_empty()).then(|| Phase::of(&times, flops, memory.peak_mib()));
    profile::start(opts.device);
    for (i, t) in profiled(&timed, &times, opts.seconds_per_phase) {
        memory.make_room_for((i, t));
        profile::section(profile::FRAME, || {
            train_on(model, &mut adam, &scenes[i], ghosts[i].as_ref(), t)
        });
    }
    TrainingTiming {
        phase,
        memory,
        profile: profile::stop(),
        frames: timed.iter().zip(&times).map(|(&(i, t), &ms)| (i, t, ms)).collect(),
    }
}

/// One training step on frame `t` of `scene`, its input window and target included (well
/// under a millisecond of the step's time).
fn train_on(model: &LearnedSimulator, adam: &mut Adam, scene: &EvalScene, ghosts: Option<&GhostSelector>, t: usize) {
    let history = History::from_frames(&scene.window(t, model.config.history));
    let target = true_accelerations(&scene.positions, scene.particles, t);
    update(model, adam, &scene.statics, ghosts, &history, &target, PROBE_UPDATE);
}

/// The timed and profiled training steps' settings: a fixed grid, a small step, no recomputation.
const PROBE_UPDATE: UpdateSettings = UpdateSettings {
    origin: [0.0; 3],
    learning_rate: 1e-4,
    checkpoint: false,
};

#[cfg(test)]
mod tests {
    use super::profiled;

    #[test]
    fn the_profile_spreads_over_the_timed_frames_within_a_third_of_the_phase() {
        let timed: Vec<(usize, usize)> = (0..20).map(|k| (k % 5, 5 + k)).collect();
        // Fast frames: eight of them, spread (every third timed frame).
        let fast = profiled(&timed, &[10.0; 20], 6.0);
        assert_eq!(fast.len(), 7, "every third of 20: frames 0, 3, ..., 18");
        assert_eq!(fast[1], timed[3]);
        // Frames of 7 s (GNS) against a 6 s phase: the first alone, not 8 x 7 s.
        assert_eq!(profiled(&timed[..3], &[7000.0; 3], 6.0), vec![timed[0]]);
        assert!(profiled(&[], &[], 6.0).is_empty());
    }
}
