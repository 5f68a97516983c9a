//! Renders of the ground truth beside each model's rollout.

use super::*;

pub(super) fn renders_section(w: &mut Writer, dir: &Path) -> Result<()> {
    w.md += "## Renders (paper figures 1 and 8)\n\nThe first test scene: ground truth above each model's rollout, side view \
             (x across, y up), water blue, sand ochre, snow pale cyan, obstacle surfaces grey. `harness export --format vtk \
             --scene <file>` writes any of these files for ParaView (`rollouts/`).\n\n";
    let records: Vec<AccuracyRecord> = stages(dir)?;
    let tests: Vec<&AccuracyRecord> = records
        .iter()
        .filter(|r| r.accuracy.split == "test" && r.rollout_file.is_some())
        .collect();
    let mut kinds: Vec<_> = tests.iter().map(|r| r.dataset_kind).collect();
    kinds.dedup();
    for kind in kinds {
        let of: Vec<&&AccuracyRecord> = tests.iter().filter(|r| r.dataset_kind == kind).collect();
        let Some(truth_path) = of[0].truth_file.as_ref() else {
            continue;
        };
        let truth = Scene::read(truth_path)?;
        let rollouts: Vec<(String, Scene)> = of
            .iter()
            .filter_map(|r| Some((r.accuracy.model.clone(), Scene::read(r.rollout_file.as_ref()?).ok()?)))
            .collect();
        // Frames spread over the longest rollout, so the late frames show; a shorter rollout
        // (GNS's few frames) shows its last frame there, labelled as such.
        let longest = rollouts
            .iter()
            .map(|r| r.1.header.frames)
            .max()
            .unwrap_or(truth.header.frames)
            .min(truth.header.frames);
        let frames: Vec<usize> = (0..4).map(|k| k * (longest - 1) / 3).collect();
        let materials: Vec<u8> = truth.particle_type.iter().map(|m| m.code()).collect();
        let mut panels = Vec::new();
        for (label, scene) in
            std::iter::once(("ground truth".to_string(), &truth)).chain(rollouts.iter().map(|(n, s)| (n.clone(), s)))
        {
            for &f in &frames {
                let shown = f.min(scene.header.frames.saturating_sub(1));
                panels.push(Panel {
                    label: if shown < f {
                        format!("{label}, frame {shown} (its last)")
                    } else {
                        format!("{label}, frame {f}")
                    },
                    points: triples(scene.frame(shown)),
                    materials: materials.clone(),
                });
            }
        }
        // A few thousand surface samples are enough to show the shapes.
        let step = (truth.obstacle_surface.len() / 3000).max(1);
        let render = Render {
            title: format!(
                "{}/{} ({} dataset)",
                truth.header.split,
                truth.header.index,
                kind.label()
            ),
            domain_min: truth.header.domain_min,
            domain_max: truth.header.domain_max,
            obstacles: truth.obstacle_surface.iter().step_by(step).copied().collect(),
            panels,
            columns: frames.len(),
        };
        w.figure(
            &render,
            &format!("render-{}", kind.label()),
            &format!("ground truth and rollouts, {} dataset", kind.label()),
        )?;
    }
    Ok(())
}
