//! Where a frame's time goes: the simulator's stages (graph building, each network step,
//! integration, the backward pass and the update) timed by name while a profile is on. Off, a
//! section costs one atomic load, so the stages are marked in the code the timings measure.
//! On a GPU each section synchronises the device at both ends (its kernels run asynchronously),
//! which slows the frame: profile in a pass of its own, never during a timing.
//! A profile times the thread that started it: sections entered on other threads (another
//! test, a caller's own pool) are not its frame's and are left out.

use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::{self, ThreadId};
use std::time::Instant;

use tch::Device;

use crate::runtime::sync;

/// The section a profiled frame runs in: the others' shares are of its time.
pub const FRAME: &str = "frame";

/// The linear layers' matrix products (`fcn`), in whichever stage runs them: a section that
/// cuts across the others, so its share overlaps theirs.
pub const LINEAR_PRODUCTS: &str = "linear layers: products (in every stage)";

static ON: AtomicBool = AtomicBool::new(false);
static STATE: Mutex<State> = Mutex::new(State {
    device: Device::Cpu,
    owner: None,
    sections: Vec::new(),
});

struct State {
    device: Device,
    /// The thread that started the profile: the only one whose sections it records.
    owner: Option<ThreadId>,
    /// (name, total ms, calls) in the order first seen.
    sections: Vec<(String, f64, usize)>,
}

/// One stage's share of the profiled frames.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Section {
    pub name: String,
    /// Total over the profiled frames.
    pub ms: f64,
    pub calls: usize,
}

/// Starts a profile on `device`, dropping what an earlier one collected.
pub fn start(device: Device) {
    let mut s = STATE.lock().expect("profile lock");
    s.device = device;
    s.owner = Some(thread::current().id());
    s.sections.clear();
    ON.store(true, Ordering::Release);
}

/// Stops the profile and returns its sections, in the order first entered.
pub fn stop() -> Vec<Section> {
    ON.store(false, Ordering::Release);
    let mut s = STATE.lock().expect("profile lock");
    s.owner = None;
    s.sections
        .drain(..)
        .map(|(name, ms, calls)| Section { name, ms, calls })
        .collect()
}

/// Held by the tests that start a profile: a profile is the process's, so two at once would
/// clear each other's sections.
#[cfg(test)]
pub(crate) static TESTS: Mutex<()> = Mutex::new(());

pub fn is_on() -> bool {
    ON.load(Ordering::Acquire)
}

/// Runs `f`, adding its time to the section `name` when a profile is on. Sections nest: an
/// outer one's time includes its inner ones'.
pub fn section<T>(name: &str, f: impl FnOnce() -> T) -> T {
    if !is_on() {
        return f();
    }
    let device = {
        let s = STATE.lock().expect("profile lock");
        if s.owner != Some(thread::current().id()) {
            drop(s);
            return f();
        }
        s.device
    };
    sync(device);
    let start = Instant::now();
    let out = f();
    sync(device);
    let ms = start.elapsed().as_secs_f64() * 1e3;
    let mut s = STATE.lock().expect("profile lock");
    match s.sections.iter_mut().find(|(n, _, _)| n == name) {
        Some(entry) => {
            entry.1 += ms;
            entry.2 += 1;
        }
        None => s.sections.push((name.to_string(), ms, 1)),
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sections_add_up_by_name_on_the_profiling_thread_only_and_cost_nothing_when_off() {
        let _one_profile = TESTS.lock().unwrap_or_else(|e| e.into_inner());
        let spin = |ms: u64| std::thread::sleep(std::time::Duration::from_millis(ms));
        section("before", || spin(1));
        start(Device::Cpu);
        for _ in 0..3 {
            section("outer", || {
                section("inner", || spin(2));
            });
        }
        std::thread::spawn(move || section("elsewhere", || spin(1)))
            .join()
            .expect("other thread");
        let out = stop();
        section("after", || spin(1));
        assert_eq!(
            out.iter().map(|s| (s.name.as_str(), s.calls)).collect::<Vec<_>>(),
            [("inner", 3), ("outer", 3)],
            "a section entered off or on another thread is not recorded; calls add up by name"
        );
        assert!(out[0].ms >= 6.0, "three 2 ms sleeps take at least 6 ms: {out:?}");
        assert!(
            out[1].ms >= out[0].ms,
            "an outer section includes its inner one: {out:?}"
        );
        assert!(stop().is_empty(), "a stopped profile holds nothing");
    }
}
