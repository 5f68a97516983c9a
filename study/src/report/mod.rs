//! `results/<name>/REPORT.md` with its tables (CSV, Parquet, markdown) and figures (PNG, SVG),
//! from the stage results alone: `make figures` calls this without recomputing anything.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use dataset::{Scene, triples};
use serde::de::DeserializeOwned;

use crate::curves::{Metric, XAxis};
use crate::figures::{self, BASELINE_COLOUR, LinePlot, Panel, Render, Series, Style};
use crate::records::{AccuracyRecord, BudgetsRecord, Family, SleepingRollout, SolverRecord, SolverScene, SweepPoint};
use crate::stages::{Record, Stage};
use crate::{DatasetKind, TrainedRun};
use eval::accuracy::{HORIZONS, Summary};
use eval::bench_models::ModelsBench;
use eval::paired::PairedRatio;
use eval::scaling::{Axis, Point, log_log_slope};
use eval::stability::Outcome;
use tables::{self, Cell, TableBuilder};
use train::LogRow;

mod accuracy;
mod budgets;
mod checks;
mod curves;
mod renders;
mod scaling;
mod solver;
mod sweep;
#[cfg(test)]
mod tests;
mod timing;

use accuracy::*;
use budgets::*;
use checks::*;
use curves::*;
use renders::*;
use scaling::*;
use solver::*;
use sweep::*;
use timing::*;

fn read<T: DeserializeOwned>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).with_context(|| format!("{}: cannot read", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{}: not a stage result of this build", path.display()))
}

/// Every record of `T`'s family (`crate::stages`), in key order.
fn stages<T: Record>(dir: &Path) -> Result<Vec<T>> {
    let prefix = T::FAMILY.prefix();
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir.join("stages"))
        .with_context(|| format!("{}: no stage results (run `make bench` first)", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension().is_some_and(|e| e == "json")
                && p.file_stem().is_some_and(|s| s.to_string_lossy().starts_with(prefix))
        })
        .collect();
    paths.sort();
    paths.iter().map(|p| read(p)).collect()
}

/// Where `stage`'s record is.
fn stage_path(dir: &Path, stage: Stage) -> PathBuf {
    dir.join("stages").join(format!("{}.json", stage.key()))
}

fn flatten<T>(v: Vec<Vec<T>>) -> Vec<T> {
    v.into_iter().flatten().collect()
}

struct Writer {
    dir: PathBuf,
    md: String,
}

impl Writer {
    fn table(&mut self, t: TableBuilder, name: &str) -> Result<()> {
        if t.is_empty() {
            self.md += "_No results yet for this section._\n\n";
            return Ok(());
        }
        let md = tables::write(t, &self.dir.join("tables"), name)?;
        let _ = write!(self.md, "{md}\n(`tables/{name}.csv`, `.parquet`)\n\n");
        Ok(())
    }

    /// `stage`'s record, or None after saying in the report that it is not measured yet.
    fn record<T: DeserializeOwned>(&mut self, dir: &Path, stage: Stage) -> Result<Option<T>> {
        let path = stage_path(dir, stage);
        if !path.exists() {
            self.md += "_Not measured yet._\n\n";
            return Ok(None);
        }
        read(&path).map(Some)
    }

    fn figure(&mut self, f: &impl figures::Figure, stem: &str, caption: &str) -> Result<()> {
        figures::save(f, &self.dir.join("figures"), stem).map_err(anyhow::Error::msg)?;
        let _ = write!(
            self.md,
            "![{caption}](figures/{stem}.png)\n\n_{caption}_ (`figures/{stem}.svg`)\n\n"
        );
        Ok(())
    }
}

/// Rows of a run's log.csv: (step, one_step_train, one_step_valid, rollout_train, rollout_valid).
/// A run's evaluations: step, one-step train and valid, rollout train and valid, training seconds.
pub fn write(dir: &Path) -> Result<PathBuf> {
    let mut w = Writer {
        dir: dir.to_path_buf(),
        md: String::new(),
    };
    let name = dir
        .file_name()
        .map_or("bench".into(), |n| n.to_string_lossy().into_owned());
    let times = std::fs::read_to_string(dir.join("stages").join("times.csv")).unwrap_or_default();
    // A stage redone (its result deleted, the bench rerun) counts with its latest time only.
    let latest: std::collections::BTreeMap<&str, f64> = times
        .lines()
        .filter_map(|l| l.rsplit_once(',').and_then(|(k, v)| Some((k, v.parse::<f64>().ok()?))))
        .collect();
    let total: f64 = latest.values().sum();
    let _ = write!(
        w.md,
        "# hgbench report: `{name}`\n\nMade by `make bench` from `{}`; `make figures` redraws it from `stages/`. \
         The stages took {:.0} min of measured work in all (`stages/times.csv`; the build and stages kept from an \
         earlier run are not in it).\n\n",
        dir.join(crate::CONFIG_STAMP).display(),
        total / 60.0
    );
    let runs: Vec<TrainedRun> = stages(dir)?;
    accuracy_section(&mut w, dir, &runs)?;
    predictability_section(&mut w, dir)?;
    budgets_section(&mut w, dir)?;
    timing_section(&mut w, dir)?;
    solver_section(&mut w, dir)?;
    physics_section(&mut w, dir)?;
    sweep_section(&mut w, dir)?;
    scaling_section(&mut w, dir)?;
    stability_section(&mut w, dir)?;
    renders_section(&mut w, dir)?;
    let path = dir.join("REPORT.md");
    std::fs::write(&path, &w.md).with_context(|| format!("{}", path.display()))?;
    Ok(path)
}
