//! Random bytes and random mutations of valid inputs, fed to every config parser and to the
//! scene reader: each must answer with an error (or a value), never a panic. A few thousand
//! cases here; `make fuzz` runs many more (PROPTEST_CASES).

use dataset::config::DatasetConfig;
use dataset::config_file::ConfigFile;
use dataset::{Manifest, Scene};
use proptest::prelude::*;

/// `make fuzz` multiplies every test's cases by HGBENCH_FUZZ_FACTOR for a longer run.
fn cases(default: u32) -> u32 {
    let factor: u32 = std::env::var("HGBENCH_FUZZ_FACTOR")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1);
    default * factor
}

const QUICK: &str = include_str!("../../configs/dataset/quick.toml");

/// A valid config with one line replaced by `key = value`, or with bytes overwritten.
fn mutated_config() -> impl Strategy<Value = String> {
    let values = prop_oneof![
        Just("nan".to_string()),
        Just("inf".to_string()),
        Just("-inf".to_string()),
        Just("-1".to_string()),
        Just("0".to_string()),
        Just("1e300".to_string()),
        Just("1000000000".to_string()),
        Just("\"text\"".to_string()),
        Just("[1, 2]".to_string()),
        any::<f64>().prop_map(|v| format!("{v:?}")),
        any::<i64>().prop_map(|v| v.to_string()),
    ];
    let lines: Vec<String> = QUICK.lines().map(str::to_string).collect();
    let n = lines.len();
    prop_oneof![
        (0..n, values).prop_map(move |(i, v)| {
            let mut l = lines.clone();
            if let Some((key, _)) = l[i].split_once('=') {
                l[i] = format!("{key}= {v}");
            }
            l.join("\n")
        }),
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| {
            let mut bytes = QUICK.as_bytes().to_vec();
            let i = i % bytes.len();
            bytes[i] = b;
            String::from_utf8_lossy(&bytes).into_owned()
        }),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(cases(1000)))]

    #[test]
    fn random_text_never_panics_the_dataset_config_parser(text in "\\PC{0,200}") {
        let _ = DatasetConfig::parse(&text).map(|c| c.check());
    }

    #[test]
    fn a_mutated_dataset_config_is_read_or_refused_without_a_panic(text in mutated_config()) {
        if let Ok(c) = DatasetConfig::parse(&text) {
            // A config that passes its checks has values the generator can take.
            if c.check().is_ok() {
                prop_assert!(c.frames >= 2 && c.solver.cfl > 0.0 && c.solver.cfl <= 1.0);
                prop_assert!(c.solver.frame_dt.is_finite() && c.scene.clearance_cells.is_finite());
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(cases(200)))]

    #[test]
    fn a_scene_file_with_flipped_bytes_is_read_or_refused_without_a_panic(
        flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..8)
    ) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.h5");
        dataset::synthetic::damped_fall_scene(0, 8, 4, "train").write(&path).unwrap();
        let mut bytes = std::fs::read(&path).unwrap();
        for (i, b) in flips {
            let i = i % bytes.len();
            bytes[i] ^= b | 1;
        }
        std::fs::write(&path, &bytes).unwrap();
        if let Err(e) = Scene::read(&path) {
            prop_assert!(e.to_string().contains("s.h5"), "{e}");
        }
    }

    #[test]
    fn random_bytes_as_a_manifest_are_refused_naming_the_file(bytes in proptest::collection::vec(any::<u8>(), 0..300)) {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join(dataset::manifest::MANIFEST_FILE), &bytes).unwrap();
        if let Err(e) = Manifest::read(dir.path()) {
            prop_assert!(e.to_string().contains("manifest.json"), "{e}");
        }
    }
}
