//! The model configs' parsing, defaults and refusals.

use super::*;

/// The shortest HGN config: every other key at its default.
const MINIMAL_HGN: &str = "name = \"x\"\narchitecture = \"hgn\"\nmessage_passing = 2\nobstacles = \"normals\"\n";

fn parse(text: &str) -> Result<ModelConfig, String> {
    dataset::config_file::parse(text)
}

#[test]
fn every_shipped_model_config_reads_and_writes_back_the_same() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/model");
    let mut seen = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        let config = ModelConfig::load(&path).unwrap_or_else(|e| panic!("{e}"));
        let again = parse(&toml::to_string(&config).unwrap()).unwrap();
        assert_eq!(again, config, "{}", path.display());
        seen += 1;
    }
    assert!(seen >= 4, "hgn, hgn-small, gns, gns-ghost");
}

#[test]
fn a_key_of_the_other_architecture_is_refused_with_whose_it_is() {
    let hgn = MINIMAL_HGN;
    let gns = "name = \"x\"\narchitecture = \"gns\"\nmessage_passing = 2\nobstacles = \"normals\"\n";
    let config = parse(hgn).unwrap();
    assert_eq!(config.shape(), "HGN M=2 L=4 width=128");
    assert_eq!(config.obstacles(), ObstacleInput::Normals);
    let cases = [
        (format!("{gns}levels = 3\n"), "levels is an HGN setting"),
        (format!("{hgn}ghost_range_radii = 5.0\n"), "HGN has none"),
        (
            gns.replace("\"normals\"", "\"none\"") + "ghost_range_radii = 5.0\n",
            "only with obstacles",
        ),
        (hgn.replace("\"normals\"", "\"ghost-particles\""), "GNS baseline"),
        (format!("{hgn}level = 3\n"), "unknown field `level`"),
    ];
    for (text, expected) in cases {
        let e = parse(&text).unwrap_err();
        assert!(e.contains(expected), "{text}: {e}");
    }
    let ghost = parse(&gns.replace("\"normals\"", "\"ghost-particles\"")).unwrap();
    assert_eq!(
        ghost.network,
        NetworkConfig::Gns(GnsConfig {
            message_passing: 2,
            obstacles: GnsObstacles::GhostParticles { range_radii: 10.0 }
        })
    );
    assert_eq!(ghost.without_obstacles().obstacles(), ObstacleInput::None);
}

/// `text`, written to a file `name`, is refused by `ModelConfig::load` with an error that
/// holds every `expected` piece.
fn refused_on_load(name: &str, text: &str, expected: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(name);
    std::fs::write(&path, text).unwrap();
    let e = ModelConfig::load(&path).unwrap_err().to_string();
    for piece in expected {
        assert!(e.contains(piece), "{piece} not in: {e}");
    }
}

#[test]
fn walls_project_by_default_none_round_trips_and_an_unknown_value_is_refused() {
    let hgn = MINIMAL_HGN;
    assert_eq!(parse(hgn).unwrap().walls, Walls::Project);
    let free = parse(&format!("{hgn}walls = \"none\"\n")).unwrap();
    assert_eq!(free.walls, Walls::None);
    assert_eq!(parse(&toml::to_string(&free).unwrap()).unwrap(), free);
    assert!(!toml::to_string(&parse(hgn).unwrap()).unwrap().contains("walls"));
    refused_on_load(
        "hgn-bounce.toml",
        &format!("{hgn}walls = \"bounce\"\n"),
        &["hgn-bounce.toml", "walls", "bounce", "`project` or `none`"],
    );
}

#[test]
fn obstacle_contact_is_none_by_default_project_round_trips_and_an_unknown_value_is_refused() {
    let hgn = MINIMAL_HGN;
    assert_eq!(parse(hgn).unwrap().obstacle_contact, ObstacleContact::None);
    let held = parse(&format!("{hgn}obstacle_contact = \"project\"\n")).unwrap();
    assert_eq!(held.obstacle_contact, ObstacleContact::Project);
    assert_eq!(parse(&toml::to_string(&held).unwrap()).unwrap(), held);
    assert!(
        !toml::to_string(&parse(hgn).unwrap())
            .unwrap()
            .contains("obstacle_contact")
    );
    refused_on_load(
        "hgn-stick.toml",
        &format!("{hgn}obstacle_contact = \"stick\"\n"),
        &["hgn-stick.toml", "obstacle_contact", "stick", "`none` or `project`"],
    );
}

#[test]
fn precision_reads_f32_by_default_and_an_unknown_one_is_refused_with_the_file_and_key() {
    let hgn = MINIMAL_HGN;
    assert_eq!(parse(hgn).unwrap().precision, Precision::F32);
    let bf16 = parse(&format!("{hgn}precision = \"bf16\"\n")).unwrap();
    assert_eq!(bf16.precision, Precision::Bf16);
    assert!(toml::to_string(&bf16).unwrap().contains("precision = \"bf16\""));
    assert!(
        !toml::to_string(&parse(hgn).unwrap()).unwrap().contains("precision"),
        "f32 is left out, so configs and checkpoints written before the key read and write the same"
    );
    refused_on_load(
        "hgn-fp8.toml",
        &format!("{hgn}precision = \"fp8\"\n"),
        &["hgn-fp8.toml", "precision", "fp8", "`f32` or `bf16`"],
    );
}

#[test]
fn normal_reach_is_zero_by_default_round_trips_and_needs_the_normals() {
    let hgn = MINIMAL_HGN;
    assert_eq!(parse(hgn).unwrap().normal_reach, 0);
    assert!(!toml::to_string(&parse(hgn).unwrap()).unwrap().contains("normal_reach"));
    let reach = parse(&format!("{hgn}normal_reach = 2\n")).unwrap();
    assert_eq!(reach.normal_reach, 2);
    assert_eq!(parse(&toml::to_string(&reach).unwrap()).unwrap(), reach);
    assert_eq!(
        reach.feature_width(),
        parse(hgn).unwrap().feature_width(),
        "the same three numbers"
    );
    assert_eq!(reach.clone().without_obstacles().normal_reach, 0);
    let blind = hgn.replace("\"normals\"", "\"none\"");
    refused_on_load(
        "hgn-blind.toml",
        &format!("{blind}normal_reach = 2\n"),
        &["hgn-blind.toml", "normal_reach", "obstacles = \"normals\""],
    );
    refused_on_load(
        "hgn-far.toml",
        &format!("{hgn}normal_reach = 9\n"),
        &["hgn-far.toml", "normal_reach"],
    );
}

#[test]
fn sizes_no_machine_can_build_and_non_finite_rates_are_refused_naming_the_key() {
    let hgn = MINIMAL_HGN;
    for (text, key) in [
        (format!("{hgn}type_embedding = -1\n"), "type_embedding"),
        (format!("{hgn}latent = 1000000000\n"), "latent"),
        (format!("{hgn}levels = 1000000000\n"), "levels"),
        (
            hgn.replace("message_passing = 2", "message_passing = 1000000000"),
            "message_passing",
        ),
        (format!("{hgn}radius = inf\n"), "radius"),
        (format!("{hgn}radius = 1e-9\n"), "radius"),
    ] {
        let e = parse(&text).and_then(|c| c.validate()).unwrap_err();
        assert!(e.contains(key), "{text}: {e}");
    }
}
