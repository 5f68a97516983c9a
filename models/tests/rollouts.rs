//! Rollouts: blow-ups named, the walls' projection, sleeping particles.

mod common;

use common::torch_rng;
use models::rollout::rollout;
use models::trajectory::BlowUpLimits;
use models::{Architecture, LearnedSimulator, ModelConfig, Normaliser, SceneStatics, Walls};
use tch::Device;

/// Statistics that turn any network output into accelerations of ~1e3 domains a frame, upward
/// on average.
fn out_of_the_box() -> Normaliser {
    Normaliser {
        acceleration_mean: [5e2; 3],
        acceleration_std: [1e3; 3],
        ..Normaliser::identity()
    }
}

#[test]
fn a_blowing_up_rollout_stops_with_the_frame_and_the_particles_named() {
    let _rng = torch_rng();
    let scene = common::damped_fall_scene(5, 60, 30, "valid");
    let statics = SceneStatics::of(&scene);
    let m = common::small_model(Architecture::Hgn).history;
    let init: Vec<&[f32]> = (0..=m).map(|t| scene.frame(t)).collect();
    // Denormalised accelerations of ~1e3 domains per frame: out of the box at once.
    let huge = out_of_the_box();
    tch::manual_seed(6);
    // Without the walls' projection (with it, the particles would stay in the box: below).
    let free = ModelConfig {
        walls: Walls::None,
        ..common::small_model(Architecture::Hgn)
    };
    let model = LearnedSimulator::new(free, huge, Device::Cpu);
    let r = rollout(&model, &statics, &init, 30, BlowUpLimits::default());
    let b = r.blow_up.expect("a blow-up is reported");
    assert_eq!(b.frame(), m + 1);
    assert_eq!(r.frames, m + 1, "only the given frames are kept");
    let text = b.to_string();
    assert!(
        text.contains(&format!("frame {}", m + 1))
            && text.contains("60 particles")
            && text.contains("first: [0, 1, 2, 3, 4]"),
        "{text}"
    );

    let nan = Normaliser {
        acceleration_mean: [f32::NAN; 3],
        ..Normaliser::identity()
    };
    let model = LearnedSimulator::new(common::small_model(Architecture::Gns), nan, Device::Cpu);
    let r = rollout(&model, &statics, &init, 30, BlowUpLimits::default());
    assert!(
        matches!(r.blow_up, Some(models::trajectory::BlowUp::NonFinite { count: 60, .. })),
        "{:?}",
        r.blow_up
    );
}

#[test]
fn with_projecting_walls_a_rollout_pushed_out_of_the_domain_stays_inside_it() {
    // The solver's walls hold every particle inside the domain's box; a rollout with
    // `walls = "project"` must too, however wrong the network. Its criterion: every position
    // of every predicted frame within the box (without the walls, the same network leaves it).
    let _rng = torch_rng();
    let scene = common::damped_fall_scene(5, 60, 30, "valid");
    let statics = SceneStatics::of(&scene);
    let config = common::small_model(Architecture::Hgn);
    assert_eq!(config.walls, Walls::Project, "the default");
    let m = config.history;
    let init: Vec<&[f32]> = (0..=m).map(|t| scene.frame(t)).collect();
    // Accelerations of ~1e3 domains per frame, upward on average, and a limit on speed no
    // clamped step reaches: the walls, not the blow-up check, are what is tested.
    let huge = out_of_the_box();
    tch::manual_seed(6);
    let model = LearnedSimulator::new(config, huge, Device::Cpu);
    let limits = BlowUpLimits {
        speed_fraction: 10.0,
        ..BlowUpLimits::default()
    };
    let r = rollout(&model, &statics, &init, 12, limits);
    assert!(r.blow_up.is_none(), "{:?}", r.blow_up);
    assert_eq!(r.frames, 12);
    let (lo, hi) = (statics.domain_min, statics.domain_max);
    for t in m + 1..r.frames {
        for (i, p) in r.frame(t).chunks(3).enumerate() {
            assert!(
                (0..3).all(|k| p[k] >= lo[k] && p[k] <= hi[k]),
                "frame {t}, particle {i}: {p:?}"
            );
        }
    }
    // And the same network without the walls leaves the box at the first predicted frame.
    let free = model.with_walls(Walls::None);
    let r = rollout(&free, &statics, &init, 12, limits);
    assert!(
        matches!(r.blow_up, Some(models::trajectory::BlowUp::Escaped { .. })),
        "{:?}",
        r.blow_up
    );
}

#[test]
fn a_sleeping_rollout_is_the_full_one_until_a_particle_sleeps_and_then_holds_it_still() {
    use models::rollout::rollout_with;
    use models::sleep::SleepRule;
    let _rng = torch_rng();
    let scene = common::damped_fall_scene(5, 60, 30, "valid");
    let statics = SceneStatics::of(&scene);
    let m = common::small_model(Architecture::Hgn).history;
    // Material at rest (m + 1 copies of the first frame) under a network whose accelerations
    // are ~1e-9: every particle stays still.
    let still = Normaliser {
        acceleration_std: [1e-9; 3],
        ..Normaliser::identity()
    };
    tch::manual_seed(7);
    let model = LearnedSimulator::new(common::small_model(Architecture::Hgn), still, Device::Cpu);
    let init: Vec<&[f32]> = (0..=m).map(|_| scene.frame(0)).collect();
    let full = rollout(&model, &statics, &init, 20, BlowUpLimits::default());
    let never = SleepRule {
        still_frames: u32::MAX,
        ..SleepRule::default()
    };
    let (awake_all, awake) = rollout_with(&model, &statics, &init, 20, BlowUpLimits::default(), Some(never));
    assert_eq!(
        awake_all.positions, full.positions,
        "nobody asleep: the full model's frames, bit for bit"
    );
    assert!(awake.iter().all(|&a| a == 60));
    let rule = SleepRule {
        still_frames: 3,
        ..SleepRule::default()
    };
    let (slept, awake) = rollout_with(&model, &statics, &init, 20, BlowUpLimits::default(), Some(rule));
    assert_eq!(&awake[..4], &[60, 60, 0, 0], "asleep after 3 still frames");
    let asleep_from = m + 1 + 3;
    for t in asleep_from..slept.frames {
        assert_eq!(
            slept.frame(t),
            slept.frame(asleep_from - 1),
            "frame {t}: held where they slept"
        );
    }
}
