//! The paper's ratios (section 4) from the probes: HGN against GNS, the ghost-particle GNS and
//! HGN-small, each paired over the frames both timed.

use super::*;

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

impl ModelsBench {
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
    pub(super) fn against(&self, dataset: &str, hgn: &ProbeResult, base: &ProbeResult, paper: &Paper) -> Vec<Ratio> {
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
}

/// The paper's figures for one comparison of HGN against a baseline (section 4).
pub(super) struct Paper {
    other: &'static str,
    /// Its inference and training speed-ups of HGN over `other`.
    inference: f64,
    training: f64,
    /// Whether the study must meet them (the paper claims them) or only reports them.
    is_target: bool,
}

/// `num`'s inference time over `den`'s (`paired_ratio`).
pub(super) fn inference_ratio(num: &ProbeResult, den: &ProbeResult) -> (Option<f64>, Option<(f64, f64)>, String) {
    let means = num.inference.ms_per_frame / den.inference.ms_per_frame;
    paired_ratio(&num.inference_frames, &den.inference_frames, means)
}

/// `num`'s training step time over `den`'s; nothing where either has no training phase.
pub(super) fn training_ratio(num: &ProbeResult, den: &ProbeResult) -> (Option<f64>, Option<(f64, f64)>, String) {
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
pub(super) fn paired_ratio(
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
pub(super) fn against_small(dataset: &str, hgn: &ProbeResult, small: &ProbeResult) -> [Ratio; 2] {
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
