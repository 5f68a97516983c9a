//! A worker process: reads scene ids on stdin, one per line, generates and writes each, and
//! reports on stdout with lines starting `@hgbench ` (anything else on stdout is not ours:
//! the parent ignores it). One worker = one embedded Python = one core.

use std::io::{BufRead, Write};
use std::path::Path;

use crate::generate::generate_scene;
use dataset::config::{DatasetConfig, SceneId};
use dataset::resources::process_cpu_seconds;

pub const TAG: &str = "@hgbench ";

/// What a worker reports to the pool.
#[derive(Debug, Clone, PartialEq)]
pub enum Report {
    Frame {
        id: SceneId,
        frame: usize,
    },
    Done {
        id: SceneId,
        frames: usize,
        cpu_seconds: f64,
    },
    Failed {
        id: SceneId,
        message: String,
    },
}

impl Report {
    pub fn to_line(&self) -> String {
        match self {
            Report::Frame { id, frame } => format!("{TAG}frame {id} {frame}"),
            Report::Done {
                id,
                frames,
                cpu_seconds,
            } => format!("{TAG}done {id} {frames} {cpu_seconds}"),
            // The message may hold newlines (Python tracebacks): keep it on one line.
            Report::Failed { id, message } => format!("{TAG}failed {id} {}", message.replace('\n', "\\n")),
        }
    }

    pub fn parse(line: &str) -> Option<Report> {
        let rest = line.strip_prefix(TAG)?;
        let mut it = rest.splitn(3, ' ');
        let (kind, id) = (it.next()?, it.next()?.parse().ok()?);
        let tail = it.next().unwrap_or("");
        match kind {
            "frame" => Some(Report::Frame {
                id,
                frame: tail.parse().ok()?,
            }),
            "done" => {
                let (f, c) = tail.split_once(' ')?;
                Some(Report::Done {
                    id,
                    frames: f.parse().ok()?,
                    cpu_seconds: c.parse().ok()?,
                })
            }
            "failed" => Some(Report::Failed {
                id,
                message: tail.replace("\\n", "\n"),
            }),
            _ => None,
        }
    }
}

/// A worker must not outlive its pool. The embedded Python installs its own SIGINT handler,
/// so a terminal's Ctrl-C stops the pool and not its workers: ask the kernel to send SIGTERM
/// (which the interpreter leaves alone) when the parent dies, and go at once if it is gone
/// already.
fn die_with_parent() {
    // SAFETY: prctl with PR_SET_PDEATHSIG takes a signal number and touches no memory of ours.
    unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) };
    // SAFETY: getppid has no preconditions.
    if unsafe { libc::getppid() } == 1 {
        std::process::exit(1);
    }
}

/// Runs until stdin closes. Returns an error only for a broken pipe to the parent.
pub fn run_worker(config_path: &Path, out_dir: &Path) -> std::io::Result<()> {
    die_with_parent();
    let stdout = std::io::stdout();
    let report = |r: Report| -> std::io::Result<()> {
        let mut out = stdout.lock();
        writeln!(out, "{}", r.to_line())?;
        out.flush()
    };
    let (config, text) = match DatasetConfig::load(config_path) {
        Ok(c) => c,
        Err(e) => {
            // Every requested scene fails with the same message.
            for line in std::io::stdin().lock().lines() {
                if let Ok(id) = line?.trim().parse() {
                    report(Report::Failed {
                        id,
                        message: e.to_string(),
                    })?;
                }
            }
            return Ok(());
        }
    };
    for line in std::io::stdin().lock().lines() {
        let line = line?;
        let Ok(id) = line.trim().parse::<SceneId>() else {
            continue;
        };
        let cpu0 = process_cpu_seconds();
        let mut frame_error = None;
        let result = generate_scene(&config, &text, id, |frame| {
            if frame_error.is_none() {
                frame_error = report(Report::Frame { id, frame }).err();
            }
        });
        if let Some(e) = frame_error {
            return Err(e);
        }
        let outcome = result.map_err(|e| e.to_string()).and_then(|scene| {
            scene
                .write(&out_dir.join(id.relative_path()))
                .map_err(|e| e.to_string())?;
            Ok(scene.header.frames)
        });
        match outcome {
            Ok(frames) => report(Report::Done {
                id,
                frames,
                cpu_seconds: process_cpu_seconds() - cpu0,
            })?,
            Err(message) => report(Report::Failed { id, message })?,
        }
    }
    // Stdin closed: the pool has no more scenes. Finalising writes Taichi's kernel cache for
    // the next worker and the next run (the worker's log gets the reason if it cannot).
    if let Err(e) = crate::driver::shutdown() {
        eprintln!("Taichi's kernel cache was not written: {e}");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use dataset::Split;

    #[test]
    fn reports_round_trip_through_their_line() {
        let id = SceneId {
            split: Split::Valid,
            index: 3,
        };
        for r in [
            Report::Frame { id, frame: 12 },
            Report::Done {
                id,
                frames: 300,
                cpu_seconds: 41.5,
            },
            Report::Failed {
                id,
                message: "line one\nline two".into(),
            },
        ] {
            assert_eq!(Report::parse(&r.to_line()), Some(r));
        }
        assert_eq!(Report::parse("[Taichi] something else"), None);
    }
}
