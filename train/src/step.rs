//! One optimiser step: the frame drawn from its own random stream, the noisy inputs, the
//! loss (one-step or unrolled), the clipped gradients; and the frames read for it.

use super::*;

pub(super) fn step_rng(seed: u64, step: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(step);
    rng
}

/// One update from `frames_per_step` frames, each drawn from the step's own random stream.
/// Returns the mean loss, or `None` when every frame drawn had no particles (no update).
pub(super) fn train_step(
    model: &LearnedSimulator,
    adam: &mut Adam,
    readers: &mut ReaderCache,
    sampler: Option<&ImpactSampler>,
    budget: &TrainConfig,
    step: u64,
) -> Result<Option<f64>, TrainError> {
    let c = &model.config;
    let m = c.history;
    let mut rng = step_rng(budget.seed, step);
    let k = budget.frames_per_step.max(1);
    adam.zero_grad();
    let (mut total, mut count) = (0.0, 0);
    for _ in 0..k {
        // Predict frame t + 1 from frames t - m ..= t; `weight` undoes the sampler's bias.
        let (index, t, weight) = match sampler {
            Some(s) => s.draw(&mut rng),
            None => {
                let index = rng.random_range(0..readers.len());
                let frames = readers.get(index, model)?.reader.scene.header.frames;
                (index, rng.random_range(m..frames - 1), 1.0)
            }
        };
        // Pushforward: the history starts u frames earlier and the model rolls it on to t (u
        // capped at the frames a scene has before t's history). No draw without it, so the
        // random streams of runs without it are unchanged.
        let u = match budget.pushforward_steps {
            0 => 0,
            most => rng.random_range(0..=most).min(t - m),
        };
        let entry = readers.get(index, model)?;
        let n = entry.reader.scene.header.particles;
        let block = entry.reader.frames(t - m - u, m + u + 2)?;
        if n == 0 {
            continue;
        }
        let (noise, jitter) = (budget.noise_std, jitter_radius(c));
        let ex = match u {
            0 => Example::draw(&block, n, m, noise, jitter, &mut rng),
            _ => {
                let unroll = Unroll {
                    model,
                    statics: &entry.statics,
                    ghosts: entry.ghosts.as_ref(),
                    steps: u,
                };
                Example::pushed_forward(&block, n, m, unroll, noise, jitter, &mut rng)
            }
        };
        // The weighted loss is an unbiased estimate of the uniform mean: reported as such.
        total += weight
            * accumulate(
                model,
                &entry.statics,
                entry.ghosts.as_ref(),
                &ex,
                weight / k as f64,
                budget.checkpoint_activations,
                Objective::of_budget(budget),
            );
        count += 1;
    }
    if count == 0 {
        return Ok(None);
    }
    if budget.clip_grad_norm > 0.0 {
        clip_grad_norm(&model.vs.trainable_variables(), budget.clip_grad_norm);
    }
    adam.step(budget.learning_rate_at(step - 1));
    Ok(Some(total / count as f64))
}

/// `FrameSampling::Impact`: a table of every training (scene, frame) with its probability.
pub(super) struct ImpactSampler {
    /// (scene index, frame t, cumulative probability up to and including it).
    cumulative: Vec<(usize, usize, f64)>,
    /// 1 / (N p) per entry.
    weights: Vec<f64>,
}

impl ImpactSampler {
    /// Reads each training scene once: p = (1/N + e / sum e) / 2, e the frame's normalised
    /// constant-velocity error.
    pub(super) fn of_training_split(
        dir: &Path,
        paths: &[PathBuf],
        m: usize,
        normaliser: &Normaliser,
    ) -> Result<ImpactSampler, TrainError> {
        let mut entries = Vec::new();
        for (index, path) in paths.iter().enumerate() {
            let scene = EvalScene::of(Scene::read(&dir.join(path))?);
            for e in models::metrics::one_step_errors(&scene, m, 1, normaliser, |h, _| {
                models::baselines::constant_velocity(h.particles())
            }) {
                entries.push((index, e.frame, e.normalised));
            }
        }
        let n = entries.len().max(1) as f64;
        let sum: f64 = entries.iter().map(|e| e.2).sum::<f64>().max(f64::MIN_POSITIVE);
        let p: Vec<f64> = entries.iter().map(|e| 0.5 / n + 0.5 * e.2 / sum).collect();
        let mut acc = 0.0;
        let cumulative = entries
            .iter()
            .zip(&p)
            .map(|(e, p)| {
                acc += p;
                (e.0, e.1, acc)
            })
            .collect();
        Ok(ImpactSampler {
            cumulative,
            weights: p.iter().map(|p| 1.0 / (n * p)).collect(),
        })
    }

    /// (scene index, frame, weight).
    pub(super) fn draw(&self, rng: &mut impl Rng) -> (usize, usize, f64) {
        let total = self.cumulative.last().map_or(1.0, |c| c.2);
        let u = rng.random::<f64>() * total;
        let i = self
            .cumulative
            .partition_point(|c| c.2 < u)
            .min(self.cumulative.len() - 1);
        (self.cumulative[i].0, self.cumulative[i].1, self.weights[i])
    }
}

/// Scales the gradients so their global norm is at most `max_norm`.
pub(super) fn clip_grad_norm(variables: &[Tensor], max_norm: f64) {
    let grads: Vec<Tensor> = variables.iter().map(|v| v.grad()).filter(|g| g.defined()).collect();
    // One pass per gradient and no temporary the size of the weights.
    let norm = grads
        .iter()
        .map(|g| g.norm().double_value(&[]).powi(2))
        .sum::<f64>()
        .sqrt();
    if norm > max_norm {
        tch::no_grad(|| {
            for mut g in grads {
                let _ = g.g_mul_scalar_(max_norm / norm);
            }
        });
    }
}

/// Adds `weight` times the gradient of `ex`'s loss to the weights' gradients; returns the loss
/// (unweighted): the mean over particles of the squared normalised error.
pub(super) fn accumulate(
    model: &LearnedSimulator,
    statics: &SceneStatics,
    ghosts: Option<&GhostSelector>,
    ex: &Example,
    weight: f64,
    checkpoint: bool,
    objective: Objective,
) -> f64 {
    let prepared = model.prepare(statics, &ex.history, ex.origin, ghosts);
    let target = ex.normalised_target(model);
    let loss = model.backward(&prepared, checkpoint, &|pred| objective.of(&(pred - &target)) * weight);
    loss.double_value(&[]) / weight
}

/// The training objective (`TrainConfig::loss`) as a tensor function of the normalised error.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Objective {
    Mse,
    /// Quadratic up to delta, linear beyond, continuous with its slope.
    Huber {
        delta: f64,
    },
}

impl Objective {
    pub fn of_budget(budget: &TrainConfig) -> Objective {
        match (budget.loss, budget.huber_delta) {
            (TrainingLoss::Huber, Some(delta)) => Objective::Huber { delta },
            // validate() refuses huber without a delta.
            _ => Objective::Mse,
        }
    }

    /// The mean over particles of the per-particle loss summed over x, y, z; `error` is [n, 3].
    pub fn of(self, error: &Tensor) -> Tensor {
        let per_component = match self {
            Objective::Mse => error.square(),
            Objective::Huber { delta } => {
                // Selected, not blended: inside delta the value and gradient are the MSE's
                // exactly, with no cancellation of delta-sized terms.
                let a = error.abs();
                let linear = &a * (2.0 * delta) - delta * delta;
                error.square().where_self(&a.le(delta), &linear)
            }
        };
        per_component.sum_dim_intlist(1, false, Kind::Float).mean(Kind::Float)
    }
}

/// HGN's grid jitter radius (its R); GNS has no grid to jitter.
pub(super) fn jitter_radius(c: &ModelConfig) -> Option<f64> {
    match c.architecture() {
        Architecture::Hgn => Some(c.radius as f64),
        Architecture::Gns => None,
    }
}

/// One training example as the trainer draws it from m + 2 frames: the input history with
/// random-walk noise on its velocities (none for `noise_std` 0), the target accelerations of
/// the last frame adjusted for that noise as GNS does (a - e, e the last velocity's noise),
/// and HGN's grid origin, jittered in [-R, 0]^3 as the paper does (zero without a radius).
pub struct Example {
    pub history: History,
    pub target: Vec<[f32; 3]>,
    pub origin: [f64; 3],
}

/// The model's own steps a pushed-forward example's history ends in (`pushforward_steps`).
pub struct Unroll<'a> {
    pub model: &'a LearnedSimulator,
    pub statics: &'a SceneStatics,
    pub ghosts: Option<&'a GhostSelector>,
    pub steps: usize,
}

impl Example {
    /// The target accelerations normalised as the network predicts them, `[n, 3]` on its device.
    fn normalised_target(&self, model: &LearnedSimulator) -> Tensor {
        let target: Vec<f32> = self
            .target
            .iter()
            .flat_map(|a| model.normaliser.normalise_acceleration(*a))
            .collect();
        Tensor::from_slice(&target)
            .view([self.history.particles() as i64, 3])
            .to(model.device())
    }

    /// From m + 2 true frames: the history of the first m + 1, the accelerations of the last.
    pub fn draw(block: &[f32], n: usize, m: usize, noise_std: f32, jitter: Option<f64>, rng: &mut impl Rng) -> Example {
        let views: Vec<&[f32]> = block.chunks_exact(3 * n).collect();
        let history = History::from_frames(&views[..=m]);
        Example::perturbed(history, true_accelerations(block, n, m), noise_std, jitter, rng)
    }

    /// The pushforward trick, from m + 2 + u true frames: the history of the first m + 1 rolled
    /// on u steps by the model (no gradients), then perturbed as `draw` perturbs a true one. The
    /// target is the true acceleration at the frame the history reaches less the history's
    /// velocity error there, so the predicted next velocity is the true one: the model learns
    /// to undo its own drift as it learns to undo the input noise.
    pub fn pushed_forward(
        block: &[f32],
        n: usize,
        m: usize,
        unroll: Unroll,
        noise_std: f32,
        jitter: Option<f64>,
        rng: &mut impl Rng,
    ) -> Example {
        let u = unroll.steps;
        let views: Vec<&[f32]> = block.chunks_exact(3 * n).collect();
        let mut history = History::from_frames(&views[..=m]);
        for _ in 0..u {
            rollout::step(unroll.model, unroll.statics, &mut history, unroll.ghosts);
        }
        let truth = History::from_frames(&views[u..=u + m]);
        let mut target = true_accelerations(&block[3 * n * u..], n, m);
        for (i, a) in target.iter_mut().enumerate() {
            let (v, w) = (history.velocity(i), truth.velocity(i));
            for k in 0..3 {
                a[k] -= v[k] - w[k];
            }
        }
        Example::perturbed(history, target, noise_std, jitter, rng)
    }

    /// The input noise on `history` (its target adjusted) and HGN's jittered grid origin.
    pub(super) fn perturbed(
        mut history: History,
        mut target: Vec<[f32; 3]>,
        noise_std: f32,
        jitter: Option<f64>,
        rng: &mut impl Rng,
    ) -> Example {
        if noise_std > 0.0 {
            let noise = history.add_random_walk_noise(noise_std, rng);
            for (a, e) in target.iter_mut().zip(noise) {
                for k in 0..3 {
                    a[k] -= e[k];
                }
            }
        }
        let origin = jitter.map_or([0.0; 3], |r| std::array::from_fn(|_| -rng.random::<f64>() * r));
        Example {
            history,
            target,
            origin,
        }
    }
}

/// The training loss of `ex` without an update: the mean over particles of the squared error
/// of the normalised acceleration, as `update` computes it (and a run under `loss = "mse"`).
pub fn example_loss(
    model: &LearnedSimulator,
    statics: &SceneStatics,
    ghosts: Option<&GhostSelector>,
    ex: &Example,
) -> f64 {
    let prepared = model.prepare(statics, &ex.history, ex.origin, ghosts);
    let target = ex.normalised_target(model);
    tch::no_grad(|| {
        (model.forward(&prepared) - &target)
            .square()
            .sum_dim_intlist(1, false, Kind::Float)
            .mean(Kind::Float)
            .double_value(&[])
    })
}

/// On each of a scene's evaluated frames: the evaluation's one-step error and the training
/// loss of the same frame with grid jitter, with input noise, and with both (one draw each).
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct LossGap {
    pub frame: usize,
    pub evaluation: f64,
    pub plain: f64,
    pub jitter: f64,
    pub noise: f64,
    pub both: f64,
}

pub fn loss_gap(model: &LearnedSimulator, scene: &EvalScene, stride: usize, noise_std: f32, seed: u64) -> Vec<LossGap> {
    let m = model.config.history;
    let ghosts = model.ghost_selector(&scene.statics);
    let eval = models::metrics::model_one_step_errors(model, scene, stride);
    let mut rng = step_rng(seed, 0);
    eval.iter()
        .map(|e| {
            let t = e.frame;
            let block: Vec<f32> = (t - m..=t + 1).flat_map(|f| scene.frame(f).iter().copied()).collect();
            let mut loss = |noise: f32, jitter: bool| {
                let ex = Example::draw(
                    &block,
                    scene.particles,
                    m,
                    noise,
                    jitter.then(|| jitter_radius(&model.config)).flatten(),
                    &mut rng,
                );
                example_loss(model, &scene.statics, ghosts.as_ref(), &ex)
            };
            LossGap {
                frame: t,
                evaluation: e.normalised,
                plain: loss(0.0, false),
                jitter: loss(0.0, true),
                noise: loss(noise_std, false),
                both: loss(noise_std, true),
            }
        })
        .collect()
}

#[derive(Debug, Clone, Copy)]
pub struct UpdateSettings {
    /// Origin of HGN's grid (the training jitter).
    pub origin: [f64; 3],
    pub learning_rate: f64,
    /// GNS's activation checkpointing (`TrainConfig::checkpoint_activations`).
    pub checkpoint: bool,
}

/// One Adam update towards the accelerations `target` (frame units) of the frame `history`
/// ends at; returns the loss, the mean over particles of the squared normalised error.
pub fn update(
    model: &LearnedSimulator,
    adam: &mut Adam,
    statics: &SceneStatics,
    ghosts: Option<&GhostSelector>,
    history: &History,
    target: &[[f32; 3]],
    settings: UpdateSettings,
) -> f64 {
    let ex = Example {
        history: history.clone(),
        target: target.to_vec(),
        origin: settings.origin,
    };
    adam.zero_grad();
    let loss = accumulate(model, statics, ghosts, &ex, 1.0, settings.checkpoint, Objective::Mse);
    models::profile::section("training: optimiser update", || adam.step(settings.learning_rate));
    loss
}

pub(super) struct CachedScene {
    reader: SceneReader,
    statics: SceneStatics,
    ghosts: Option<GhostSelector>,
}

/// Open scene files, at most `capacity` at a time (the paper's 800 would exhaust file handles).
pub(super) struct ReaderCache<'a> {
    dir: &'a Path,
    paths: &'a [PathBuf],
    open: VecDeque<(usize, CachedScene)>,
    capacity: usize,
}

impl<'a> ReaderCache<'a> {
    pub(super) fn new(dir: &'a Path, paths: &'a [PathBuf], capacity: usize) -> Self {
        ReaderCache {
            dir,
            paths,
            open: VecDeque::new(),
            capacity,
        }
    }

    pub(super) fn len(&self) -> usize {
        self.paths.len()
    }

    pub(super) fn get(&mut self, index: usize, model: &LearnedSimulator) -> Result<&CachedScene, DatasetError> {
        if let Some(pos) = self.open.iter().position(|(i, _)| *i == index) {
            return Ok(&self.open[pos].1);
        }
        let reader = SceneReader::open(&self.dir.join(&self.paths[index]))?;
        let statics = SceneStatics::of(&reader.scene);
        let ghosts = model.ghost_selector(&statics);
        if self.open.len() == self.capacity {
            self.open.pop_front();
        }
        self.open.push_back((
            index,
            CachedScene {
                reader,
                statics,
                ghosts,
            },
        ));
        Ok(&self.open.back().expect("just pushed").1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn huber_is_the_squared_error_on_small_errors_and_pulls_no_harder_than_delta_on_large_ones() {
        let huber = Objective::Huber { delta: 1.0 };
        // Two particles: errors within delta, where it must equal the MSE exactly.
        let small = Tensor::from_slice(&[0.5f32, -0.25, 0.0, 0.1, 0.9, -1.0]).view([2, 3]);
        let (h, m) = (
            huber.of(&small).double_value(&[]),
            Objective::Mse.of(&small).double_value(&[]),
        );
        assert!((h - m).abs() < 1e-6, "huber {h} against mse {m} inside delta");
        // An impact-sized error of 10: 2 delta |e| - delta^2 = 19, against the MSE's 100, and its
        // gradient is 2 delta = 2, not 2 e = 20.
        let e = Tensor::from_slice(&[10.0f32, 0.0, 0.0])
            .view([1, 3])
            .set_requires_grad(true);
        let loss = huber.of(&e);
        assert!((loss.double_value(&[]) - 19.0).abs() < 1e-5);
        loss.backward();
        let g: Vec<f32> = Vec::try_from(e.grad().view([-1])).unwrap();
        assert!((g[0] - 2.0).abs() < 1e-6 && g[1] == 0.0, "gradient {g:?}");
    }

    #[test]
    fn clipping_scales_the_global_gradient_norm_down_to_the_limit_and_keeps_its_direction() {
        let vs = tch::nn::VarStore::new(Device::Cpu);
        let a = vs.root().var_copy("a", &Tensor::from_slice(&[1.0f32, 2.0]));
        let b = vs.root().var_copy("b", &Tensor::from_slice(&[2.0f32]));
        let grads = |scale: f64| {
            for mut v in vs.trainable_variables() {
                v.zero_grad();
            }
            // d/da = 2 scale a, d/db = 2 scale b: a gradient of norm 6 scale along (1, 2, 2).
            ((a.square().sum(Kind::Float) + b.square().sum(Kind::Float)) * scale).backward();
            clip_grad_norm(&vs.trainable_variables(), 1.5);
            let g: Vec<f32> = Vec::try_from(&Tensor::cat(&[a.grad(), b.grad()], 0)).unwrap();
            g
        };
        for (got, want) in grads(1.0).iter().zip([0.5f32, 1.0, 1.0]) {
            assert!((got - want).abs() < 1e-6, "clipped {got} against {want}");
        }
        // Norm 6 x 0.2 = 1.2 is under the limit: untouched.
        for (got, want) in grads(0.2).iter().zip([0.4f32, 0.8, 0.8]) {
            assert!((got - want).abs() < 1e-6, "unclipped {got} against {want}");
        }
    }

    #[test]
    fn impact_sampling_draws_large_error_frames_more_often_and_its_weights_keep_the_mean_unbiased() {
        let tmp = tempfile::tempdir().unwrap();
        let manifest = dataset::synthetic::damped_fall_dataset(tmp.path(), 2, 1, 30, 16).unwrap();
        let normaliser = Normaliser::from_stats(&manifest.stats);
        let s = ImpactSampler::of_training_split(tmp.path(), &manifest.train, 3, &normaliser).unwrap();
        let p: Vec<f64> = s
            .cumulative
            .iter()
            .scan(0.0, |prev, c| {
                let p = c.2 - *prev;
                *prev = c.2;
                Some(p)
            })
            .collect();
        assert_eq!(p.len(), 2 * (16 - 1 - 3), "every (scene, frame) a step can predict");
        assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-9);
        // E_p[w f] = mean f for any per-frame f: sum p w = 1 entry by entry means p w = 1 / N.
        let n = p.len() as f64;
        for (p, w) in p.iter().zip(&s.weights) {
            assert!((p * w - 1.0 / n).abs() < 1e-12);
            assert!(*p >= 0.5 / n, "half the mass stays uniform");
        }
        // Draws follow p: the most likely entry is drawn about p_max of the time.
        let (imax, pmax) = p
            .iter()
            .copied()
            .enumerate()
            .fold((0, 0.0), |a, (i, v)| if v > a.1 { (i, v) } else { a });
        let mut rng = step_rng(1, 1);
        let draws = 20_000;
        let hits = (0..draws)
            .filter(|_| {
                let (scene, frame, _) = s.draw(&mut rng);
                (scene, frame) == (s.cumulative[imax].0, s.cumulative[imax].1)
            })
            .count();
        let sd = (pmax * (1.0 - pmax) / draws as f64).sqrt();
        assert!(
            (hits as f64 / draws as f64 - pmax).abs() < 5.0 * sd,
            "{hits} of {draws}, p = {pmax}"
        );
    }
}
