//! Mutated model configs against the parser, the checks and the network constructor: a config
//! the checks accept must build (no panic inside libtorch), whatever the values.

use dataset::config_file::{ConfigFile, parse};
use models::{Device, LearnedSimulator, ModelConfig, Normaliser};
use proptest::prelude::*;

/// `make fuzz` multiplies every test's cases by HGBENCH_FUZZ_FACTOR for a longer run.
fn cases(default: u32) -> u32 {
    let factor: u32 = std::env::var("HGBENCH_FUZZ_FACTOR")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1);
    default * factor
}

const HGN: &str = include_str!("../../configs/model/hgn.toml");
const GNS: &str = include_str!("../../configs/model/gns-ghost.toml");

fn mutated(base: &'static str) -> impl Strategy<Value = String> {
    let values = prop_oneof![
        Just("-1".to_string()),
        Just("0".to_string()),
        Just("nan".to_string()),
        Just("inf".to_string()),
        Just("1000000000".to_string()),
        Just("\"gns\"".to_string()),
        Just("\"ghost-particles\"".to_string()),
        (1i64..300).prop_map(|v| v.to_string()),
        any::<f32>().prop_map(|v| format!("{v:?}")),
    ];
    let lines: Vec<String> = base.lines().map(str::to_string).collect();
    let n = lines.len();
    (0..n, values).prop_map(move |(i, v)| {
        let mut l = lines.clone();
        if let Some((key, _)) = l[i].split_once('=') {
            l[i] = format!("{key}= {v}");
        }
        l.join("\n")
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(cases(300)))]

    #[test]
    fn a_mutated_model_config_is_refused_or_builds(text in prop_oneof![mutated(HGN), mutated(GNS)]) {
        let Ok(config) = parse::<ModelConfig>(&text) else { return Ok(()) };
        if config.check().is_err() {
            return Ok(());
        }
        // Building is the test; keep each case small enough to be quick.
        if config.approx_parameters() < 2e7 {
            let model = LearnedSimulator::new(config, Normaliser::identity(), Device::Cpu);
            prop_assert!(model.vs.variables().len() > 2);
        }
    }

    #[test]
    fn random_text_never_panics_the_model_config_parser(text in "\\PC{0,200}") {
        let _ = parse::<ModelConfig>(&text).map(|c| c.check());
    }
}
